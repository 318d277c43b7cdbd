"""The command line a newcomer meets: every option explained."""


def test_every_option_of_every_command_has_help_text():
    import click

    from rlsar.cli import cli

    bare = []

    def walk(cmd, prefix):
        if isinstance(cmd, click.Group):
            for name, sub in cmd.commands.items():
                walk(sub, f"{prefix} {name}")
            return
        bare.extend(f"{prefix} {p.opts[0]}" for p in cmd.params
                    if isinstance(p, click.Option) and not p.help and p.name != "help")

    walk(cli, "rlsar")
    assert not bare, f"options without help: {bare}"
