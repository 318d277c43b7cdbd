"""``rlsar config``: the effective settings of a configuration and where each value came from."""

from __future__ import annotations

import dataclasses

import click

from rlsar.cli.common import cli
from rlsar.config.loading import toml_value


@cli.group("config")
def config_group() -> None:
    """Inspect configurations (docs/config.md)."""


@config_group.command()
@click.option("--config", "config_path", default="calibrated", show_default=True,
              help="TOML settings, or a built-in name (calibrated, realistic, thesis)")
def show(config_path: str) -> None:
    """Print every setting in force, as TOML, each with the configuration that set it."""
    from rlsar.config.loading import config_layers, settings_with_sources

    settings, sources = settings_with_sources(config_path)
    chain = " -> ".join(["thesis", *(layer.source for layer in config_layers(config_path))]
                        if config_path != "thesis" else ["thesis"])
    click.echo(f"# {config_path}: {chain} (later layers override earlier ones)")
    for field in dataclasses.fields(settings):
        click.echo(f"\n[{field.name}]")
        section = getattr(settings, field.name)
        for key in (f.name for f in dataclasses.fields(section)):
            source = sources.get(f"{field.name}.{key}", "default")
            click.echo(f"{key} = {toml_value(getattr(section, key))}  # {source}")
