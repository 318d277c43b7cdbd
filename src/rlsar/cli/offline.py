"""Offline commands: localize recorded logs, replay a recorded session."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from rlsar.cli.common import SessionOutputs, cli, output_file, output_options, parse_targets
from rlsar.config import load_settings
from rlsar.errors import InputDataError
from rlsar.records import ScanLog, path_length_m, read_feedback, read_reads, write_json


@cli.command()
@click.option("--measurements", "-m", required=True, type=click.Path(path_type=Path),
              help="measurements table (CSV or Parquet)")
@click.option("--feedback", "-f", required=True, type=click.Path(path_type=Path),
              help="feedback table (CSV or Parquet)")
@click.option("--config", "config_path", default="thesis", show_default=True,
              help="TOML settings (a file that extends nothing builds on thesis here), or a "
                   "built-in name (thesis, calibrated, realistic)")
@click.option("--targets", help="comma-separated target EPCs (default: every EPC seen)")
@click.option("--json", "json_out", required=True, callback=output_file,
              help="output JSON path, or - for stdout")
@output_options
def localize(measurements: Path, feedback: Path, config_path: str,
             targets: str | None, json_out: str, twin_path: Path | None, twin_live: bool,
             cloud_path: Path | None, camera: bool, no_db: bool, db_path: str | None) -> None:
    """Localize every target tag in recorded logs (thesis §3.2)."""
    settings = load_settings(config_path, base="thesis")
    target_list = parse_targets(targets)
    log = ScanLog(read_feedback(feedback), read_reads(measurements))
    check_feedback_on_track(log, settings, str(feedback))
    outputs = SessionOutputs(settings, None, twin_path=twin_path, twin_live=twin_live, db_path=db_path,
                       no_db=no_db, command="localize", source=str(measurements),
                       cloud_path=cloud_path, camera=camera)
    _localize_offline(log, settings, target_list, outputs, json_out)


FEEDBACK_SLACK_M = 1.0  # [m] feedback this far beyond the track bounds is a unit or frame error


def check_feedback_on_track(log: ScanLog, settings, where: str) -> None:
    """Refuse positions far beyond the track: millimetres for metres, or another track's frame."""
    fb, track, slack = log.feedback, settings.track, FEEDBACK_SLACK_M
    outside = np.flatnonzero((fb.x < track.x[0] - slack) | (fb.x > track.x[1] + slack)
                             | (fb.y < track.y[0] - slack) | (fb.y > track.y[1] + slack))
    if len(outside):
        i = int(outside[0])
        raise InputDataError(
            f"{where}: row {i + 1}: the antenna at ({fb.x[i]:g}, {fb.y[i]:g}) m is more than "
            f"{FEEDBACK_SLACK_M:g} m outside the track x {list(track.x)}, y {list(track.y)} of the "
            f"configuration: positions in mm instead of m, or a configuration of another track")


def _localize_offline(log: ScanLog, settings, targets, outputs, json_out: str) -> None:
    """One localization of a whole recorded log, shown to the twin and the inventory as one scan."""
    from rlsar.sar.localizer import Localizer
    from rlsar.session import StepEvent

    reads, repeats = log.reads.drop_duplicates()
    if repeats:
        click.echo(f"dropped {repeats} exact repeats of earlier reads", err=True)
        log = ScanLog(log.feedback, reads)
    localizer = Localizer(settings, targets)
    estimates = localizer.update(log)
    if len(log.reads) and localizer.unplaced_reads == len(log.reads):
        fb, r = log.feedback, log.reads
        raise InputDataError(
            f"no read lies within the feedback's time span [{fb.t[0]:.3f}, {fb.t[-1]:.3f}] s "
            f"(reads span [{r.t.min():.3f}, {r.t.max():.3f}] s): are the two files of one session?")
    path = tuple(zip(log.feedback.x.tolist(), log.feedback.y.tolist(), strict=True))
    length = path_length_m(path)
    event = StepEvent(0, (), path, log, tuple(estimates), length, length)
    for listener in outputs.listeners:
        listener(event)
    outputs.finish(estimates)
    data = {"tags": [e.to_json() for e in estimates], "unplaced_reads": localizer.unplaced_reads}
    data.update(outputs.extras())
    write_json(data, json_out)
    if json_out != "-":
        done = sum(e.converged for e in estimates)
        click.echo(f"localized {len(estimates)} tags ({done} converged), "
                   f"{localizer.unplaced_reads} reads outside the feedback span", err=True)


@cli.command()
@click.argument("directory", type=click.Path(path_type=Path))
@click.option("--config", "config_path",
              help="TOML settings, or a built-in name (calibrated, realistic, thesis); default: "
                   "the recording's own settings.toml, else calibrated")
@click.option("--targets", help="comma-separated target EPCs (default: every EPC seen)")
@click.option("--json", "json_out", required=True, callback=output_file,
              help="output JSON path, or - for stdout")
@output_options
def replay(directory: Path, config_path: str, targets: str | None, json_out: str,
           twin_path: Path | None, twin_live: bool, cloud_path: Path | None, camera: bool,
           no_db: bool, db_path: str | None) -> None:
    """Re-localize a recorded session (a --record folder) offline, with the settings it was made with."""
    from rlsar.records import SETTINGS_FILE, read_recording, read_scene

    if config_path is None:
        kept = directory / SETTINGS_FILE
        config_path = str(kept) if kept.is_file() else "calibrated"
        if kept.is_file():
            click.echo(f"using {kept}, the settings the session was recorded with", err=True)
    settings = load_settings(config_path)
    log, cut = read_recording(directory)
    for name in cut:
        click.echo(f"{directory / name}: its last line was cut off mid-write; dropped it, kept every "
                   "complete row", err=True)
    scene = read_scene(directory / "scene.json") if (directory / "scene.json").exists() else None
    target_list = parse_targets(targets) or (scene.epcs if scene is not None else None)
    check_feedback_on_track(log, settings, str(directory / "feedback"))
    outputs = SessionOutputs(settings, scene, twin_path=twin_path, twin_live=twin_live, db_path=db_path,
                       no_db=no_db, command="replay", source=str(directory),
                       cloud_path=cloud_path, camera=camera)
    _localize_offline(log, settings, target_list, outputs, json_out)


