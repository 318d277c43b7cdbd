"""The ``rlsar`` command (SPEC.md "Commands").

Every expected failure becomes one line on standard error,
``rlsar: error: <what and where>``, and exit status 2; nothing is half-written.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from rlsar.config import load_settings
from rlsar.errors import RlsarError
from rlsar.records import ScanLog, read_feedback, read_reads, write_json

EXIT_BAD_INPUT = 2


def _targets(value: str | None) -> list[str] | None:
    if value is None:
        return None
    items = [v.strip() for v in value.split(",") if v.strip()]
    if not items:
        raise click.BadParameter("give at least one EPC", param_hint="--targets")
    return items


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="rlsar")
def cli() -> None:
    """rlsar: autonomous SAR localization of passive UHF RFID tags."""


@cli.command()
@click.option("--measurements", "-m", required=True, type=click.Path(path_type=Path),
              help="measurements table (CSV or Parquet)")
@click.option("--feedback", "-f", required=True, type=click.Path(path_type=Path),
              help="feedback table (CSV or Parquet)")
@click.option("--config", "config_path", type=click.Path(path_type=Path), help="TOML settings")
@click.option("--targets", help="comma-separated target EPCs (default: every EPC seen)")
@click.option("--json", "json_out", required=True, help="output JSON path, or - for stdout")
def localize(measurements: Path, feedback: Path, config_path: Path | None,
             targets: str | None, json_out: str) -> None:
    """Localize every target tag in recorded logs (thesis §3.2)."""
    from rlsar.sar.localizer import Localizer

    settings = load_settings(config_path)
    target_list = _targets(targets)
    log = ScanLog(read_feedback(feedback), read_reads(measurements))
    localizer = Localizer(settings, target_list)
    estimates = localizer.update(log)
    result = {
        "tags": [e.to_json() for e in estimates],
        "unplaced_reads": localizer.unplaced_reads,
    }
    write_json(result, json_out)
    if json_out != "-":
        done = sum(e.converged for e in estimates)
        click.echo(f"localized {len(estimates)} tags ({done} converged), "
                   f"{localizer.unplaced_reads} reads outside the feedback span", err=True)


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _echo_progress(event) -> None:  # noqa: ANN001 - a StepEvent
    from rlsar.experiments.episode import progress_line

    click.echo(progress_line(event.step, event.distance_m, event.estimates), err=True)


@cli.command()
@click.option("--scene", "scene_path", required=True,
              help="scene.json, or a built-in scene name (store)")
@click.option("--planner", default="spiral", show_default=True, help="planner name")
@click.option("--seed", default=0, show_default=True, type=int, help="random seed")
@click.option("--max-steps", default=20, show_default=True, type=click.IntRange(min=0),
              help="planner steps after tau_init")
@click.option("--record", type=click.Path(path_type=Path),
              help="folder for measurements, feedback, trajectory and scene files")
@click.option("--config", "config_path", default="calibrated", show_default=True,
              help="TOML settings, or a built-in name (calibrated, thesis)")
@click.option("--json", "json_out", required=True, help="output JSON path, or - for stdout")
@click.option("--quiet", is_flag=True, help="no progress lines")
def simulate(scene_path: str, planner: str, seed: int, max_steps: int, record: Path | None,
             config_path: str, json_out: str, quiet: bool) -> None:
    """One closed-loop localization episode in the simulator (thesis §4.2)."""
    from rlsar.experiments.episode import load_scene, run_episode
    from rlsar.planning.registry import make_planner

    settings = load_settings(config_path)
    scene = load_scene(scene_path)
    make_planner(planner)  # an unknown name fails before anything runs
    listeners = [] if quiet else [_echo_progress]
    episode = run_episode(scene, settings, planner, seed, max_steps=max_steps,
                          listeners=listeners, record=record)
    write_json(episode.to_json(), json_out)


@cli.command()
@click.option("--scene", "scene_path", default="store", show_default=True,
              help="scene.json, or a built-in scene name (store)")
@click.option("--planners", default="random,spiral", show_default=True,
              help="comma-separated planner names")
@click.option("--rounds", default=30, show_default=True, type=click.IntRange(min=1))
@click.option("--seed", default=0, show_default=True, type=int, help="seed of the first round")
@click.option("--max-steps", default=20, show_default=True, type=click.IntRange(min=0))
@click.option("--config", "config_path", default="calibrated", show_default=True,
              help="TOML settings, or a built-in name (calibrated, thesis)")
@click.option("--workers", type=click.IntRange(min=1), help="processes (default: every core)")
@click.option("--out", required=True, type=click.Path(path_type=Path),
              help="folder for results.json, report.md and the figures")
def evaluate(scene_path: str, planners: str, rounds: int, seed: int, max_steps: int,
             config_path: str, workers: int | None, out: Path) -> None:
    """Evaluate planners over many simulated rounds (thesis chapters 5 and 6)."""
    from rlsar.experiments.episode import load_scene
    from rlsar.experiments.evaluate import evaluate as run_evaluation
    from rlsar.experiments.report import table
    from rlsar.planning.registry import make_planner

    settings = load_settings(config_path)
    scene = load_scene(scene_path)
    names = [p.strip() for p in planners.split(",") if p.strip()]
    if not names:
        raise click.BadParameter("give at least one planner", param_hint="--planners")
    for name in names:
        make_planner(name)
    with click.progressbar(length=1, label="rounds", file=sys.stderr) as bar:
        def progress(done: int, total: int) -> None:
            bar.length = total
            bar.update(done - bar.pos)

        data = run_evaluation(scene, settings, names, rounds, seed, out, max_steps=max_steps,
                              workers=workers, progress=progress)
    click.echo(table(data))
    click.echo(f"wrote {out}/results.json, report.md and figures", err=True)


@cli.command()
@click.option("--out", default="out/demo", show_default=True, type=click.Path(path_type=Path),
              help="folder for the results")
@click.option("--planner", default="greedy", show_default=True, help="planner name")
@click.option("--seed", default=1, show_default=True, type=int)
@click.option("--config", "config_path", default="calibrated", show_default=True,
              help="TOML settings, or a built-in name (calibrated, thesis)")
def demo(out: Path, planner: str, seed: int, config_path: str) -> None:
    """Simulated end-to-end localization of the thesis store, with results in a folder."""
    import numpy as np

    from rlsar.experiments.episode import load_scene, run_episode
    from rlsar.mapview import draw_map

    settings = load_settings(config_path)
    scene = load_scene("store")
    click.echo(f"rlsar demo: thesis store scene, {len(scene.tags)} tags, planner {planner}, "
               f"seed {seed}", err=True)
    episode = run_episode(scene, settings, planner, seed, listeners=[_echo_progress],
                          record=out / "recording")
    result = episode.to_json()
    write_json(result, out / "result.json")
    flown = np.array([p for i, e in enumerate(episode.result.events)
                      for p in (e.path if i == 0 else e.path[1:])])
    draw_map(out / "map.png", episode.settings, episode.result.estimates, flown, scene,
             title=f"thesis store, planner {planner}: {result['total_distance_m']:.1f} m")
    click.echo("")
    click.echo(f"{'EPC':<26}{'LoS':>5}{'x':>7}{'y':>7}{'z':>7}{'error':>8}  converged")
    for t in result["tags"]:
        err = "-" if t["error_m"] is None else f"{t['error_m']:.3f}"
        pos = [("-" if t[k] is None else f"{t[k]:.2f}") for k in "xyz"]
        click.echo(f"{t['epc']:<26}{'yes' if t['los'] else 'no':>5}{pos[0]:>7}{pos[1]:>7}"
                   f"{pos[2]:>7}{err:>8}  {'yes' if t['converged'] else 'no'}")
    errs = [t["error_m"] for t in result["tags"] if t["error_m"] is not None]
    click.echo(f"\ndistance {result['total_distance_m']:.2f} m in {result['steps']} steps after "
               f"tau_init; {sum(t['converged'] for t in result['tags'])}/{len(result['tags'])} "
               f"converged; mean 3D error {sum(errs) / max(1, len(errs)):.3f} m")
    click.echo(f"wrote {out}/result.json, {out}/map.png and {out}/recording/")


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the CLI, turning expected errors into one line and status 2."""
    try:
        cli.main(args=argv, prog_name="rlsar", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return int(exc.exit_code)
    except click.ClickException as exc:
        click.echo(f"rlsar: error: {_one_line(exc.format_message())}", err=True)
        return EXIT_BAD_INPUT
    except click.exceptions.Abort:
        click.echo("rlsar: aborted", err=True)
        return 130
    except RlsarError as exc:
        click.echo(f"rlsar: error: {_one_line(str(exc))}", err=True)
        return EXIT_BAD_INPUT
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
