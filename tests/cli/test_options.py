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


def test_every_option_with_a_default_shows_it_and_times_give_their_unit():
    import click

    from rlsar.cli import cli

    hidden, unitless = [], []
    no_default = (None, getattr(click.core, "UNSET", None))  # click 8.3 marks "none given" UNSET

    def walk(cmd, prefix):
        if isinstance(cmd, click.Group):
            for name, sub in cmd.commands.items():
                walk(sub, f"{prefix} {name}")
            return
        for p in cmd.params:
            if not isinstance(p, click.Option) or p.is_flag or p.name == "help":
                continue
            if p.default not in no_default and not p.show_default and "default" not in p.help:
                hidden.append(f"{prefix} {p.opts[0]}")
            if isinstance(p.type, click.types.FloatParamType) and "[" not in p.help:
                unitless.append(f"{prefix} {p.opts[0]}")

    walk(cli, "rlsar")
    assert not hidden, f"options whose default --help does not show: {hidden}"
    assert not unitless, f"real-valued options without a [unit] in their help: {unitless}"
