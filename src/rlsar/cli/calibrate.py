"""``rlsar calibrate``: fit the settings the packaged configurations take from simulation."""

from __future__ import annotations

from pathlib import Path

import click

from rlsar.cli.common import cli


@cli.group()
def calibrate() -> None:
    """Fit settings: on held-out simulated sessions (region), or on a site's surveyed tags (site)."""


def _names(text: str) -> tuple[str, ...]:
    return tuple(n.strip() for n in text.split(",") if n.strip())


def _rooms(text: str) -> tuple[tuple[float, float], ...]:
    """``--rooms``: FLOOR:SURFACES pairs, each reflection in [0, 1)."""
    out = []
    for item in _names(text):
        try:
            floor, surfaces = (float(v) for v in item.split(":"))
        except ValueError:
            raise click.BadParameter(f"{item!r}: expected FLOOR:SURFACES such as 0.3:0.2",
                                     param_hint="--rooms") from None
        if not (0 <= floor < 1 and 0 <= surfaces < 1):
            raise click.BadParameter(f"{item!r}: reflections must be in [0, 1)", param_hint="--rooms")
        out.append((floor, surfaces))
    return tuple(out)


@calibrate.command()
@click.option("--config", "config_path", default="calibrated", show_default=True,
              help="TOML settings, or a built-in name (calibrated, realistic, thesis)")
@click.option("--episodes", default=5, show_default=True, type=click.IntRange(min=1),
              help="sessions per planner and tag count")
@click.option("--level", default=0.95, show_default=True, type=click.FloatRange(0, 1, min_open=True,
                                                                               max_open=True),
              help="the share of located tag-steps the region is to hold [0–1]")
@click.option("--planners", default="random,spiral,greedy,ppo", show_default=True,
              help="comma-separated planners: ppo, greedy, lookahead, random, spiral")
@click.option("--tags", default="5,15,30,50", show_default=True,
              help="comma-separated tag counts of the random scenes")
@click.option("--bins", default=1, show_default=True, type=click.IntRange(min=1),
              help="coherence bins, each with its own spread (region_coherence, region_sigmas)")
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=1),
              help="processes")
@click.option("--rooms", default="", help="comma-separated FLOOR:SURFACES reflection pairs; the "
              "sessions take turns among these simulated rooms (default: the configuration's own)")
def region(config_path: str, episodes: int, level: float, planners: str, tags: str, bins: int,
           workers: int, rooms: str) -> None:
    """Fit [sar] region_sigma (or region_coherence and region_sigmas) and print the lines to use."""
    from rlsar.config import load_settings
    from rlsar.experiments.calibration import fit_region
    from rlsar.planning.registry import make_planner

    configured = load_settings(config_path).sar  # a bad config is refused before any session
    names = _names(planners)
    for name in names:
        make_planner(name)  # an unknown planner is refused before any session
    try:
        counts = tuple(int(n) for n in _names(tags))
    except ValueError:
        raise click.BadParameter(f"{tags!r}: expected tag counts such as 5,15,30",
                                 param_hint="--tags") from None
    if not counts or min(counts) < 1:
        raise click.BadParameter(f"{tags!r}: tag counts must be 1 or more", param_hint="--tags")
    fit = fit_region(config_path, episodes=episodes, level=level, planners=names, tags=counts,
                     bins=bins, workers=workers, rooms=_rooms(rooms))
    current = list(configured.region_sigmas) or configured.region_sigma
    for line in fit.lines(str(current)):
        click.echo(line)


@calibrate.command()
@click.option("--config", "config_path", required=True,
              help="the configuration the site layer extends: a TOML file or a built-in name")
@click.option("--recording", "recordings", multiple=True, required=True,
              type=click.Path(path_type=Path),
              help="a recorded folder (measurements, feedback, scene.json of surveyed tags); repeat")
@click.option("--out", "out_path", required=True, type=click.Path(path_type=Path),
              help="the TOML layer to write")
@click.option("--level", default=0.95, show_default=True,
              type=click.FloatRange(0, 1, min_open=True, max_open=True),
              help="the share of reference tags the region is to hold [0–1]")
def site(config_path: str, recordings: tuple[Path, ...], out_path: Path, level: float) -> None:
    """Fit the antenna's phase centre and the region's spread on surveyed tags; write a layer."""
    import os

    from rlsar.config import PACKAGED_CONFIGS, load_settings
    from rlsar.experiments.site import calibrate_site
    from rlsar.records import atomic_path

    settings = load_settings(config_path)
    if config_path in PACKAGED_CONFIGS or config_path == "thesis":
        base = config_path
    else:  # the layer names its base relative to itself, so the pair can move together
        base = os.path.relpath(Path(config_path).resolve(), out_path.resolve().parent)
    fit = calibrate_site(base, settings, recordings, level=level)
    with atomic_path(out_path) as tmp:
        tmp.write_text(fit.toml())
    for line in fit.toml().splitlines():
        if line.startswith("#"):
            click.echo(line[2:], err=True)
    click.echo(f"wrote {out_path}", err=True)
