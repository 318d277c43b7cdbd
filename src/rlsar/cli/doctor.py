"""``rlsar doctor``: the integrator's first command (docs/hardware.md)."""

from __future__ import annotations

import click

from rlsar.cli.common import cli
from rlsar.config import load_settings
from rlsar.errors import RlsarError


class RigNotReady(RlsarError):
    """``rlsar doctor`` found at least one problem."""


@cli.command()
@click.option("--track", "track_url", required=True,
              help="grbl port: serial:///dev/ttyACM0?baud=115200, a pyserial URL, or emulator")
@click.option("--reader", "reader_url",
              help="sim, tmr:///dev/…, or llrp://host (left out: the track alone is checked)")
@click.option("--config", "config_path", default="calibrated", show_default=True,
              help="TOML settings, or a built-in name (calibrated, realistic, thesis)")
@click.option("--scene", "scene_path", help="the sim reader's tags (default: the thesis store)")
@click.option("--scan", is_flag=True,
              help="fly the track's middle line over a tag and measure the reader's phase")
@click.option("--seed", default=0, show_default=True, type=int, help="seed of the sim reader")
def doctor(track_url: str, reader_url: str | None, config_path: str, scene_path: str | None, scan: bool,
           seed: int) -> None:
    """Check a rig: grbl's settings and state, the reader, and (with --scan) its phase.

    Prints one line per finding; exits 0 when the rig is ready, 2 otherwise.
    Without --reader only the track is checked (--scan needs a reader).
    """
    import numpy as np

    from rlsar.devices.doctor import Report, analyse_scan, check_track, config_lines, scan_line
    from rlsar.devices.grbl import GrblTrack
    from rlsar.devices.reader_urls import open_reader
    from rlsar.devices.scanner import HardwareScanner, ScanAborted
    from rlsar.sim.scene import load_scene, store_scene

    if scan and reader_url is None:
        raise click.UsageError("--scan needs --reader: the test scan measures the reader's phase")
    settings = load_settings(config_path)
    report = Report()
    emulator = None
    if track_url.startswith("emulator"):
        from urllib.parse import parse_qs, urlparse

        from rlsar.devices.grbl_emulator import GrblEmulator

        scale = float(parse_qs(urlparse(track_url).query).get("scale", ["1"])[0])
        emulator = GrblEmulator(time_scale=scale).start()
        track_url = emulator.port_url
    track = None
    try:
        click.echo("track:")
        try:
            track = GrblTrack(track_url, settings.track)
            track_ok = check_track(track, report)
        except RlsarError as exc:
            report.problem(str(exc))
            track_ok = False
        _flush(report)
        reader = None
        if reader_url is not None:
            click.echo("reader:")
            scene = (load_scene(scene_path) if scene_path else store_scene()) \
                if reader_url == "sim" else None
            try:
                reader = open_reader(reader_url, scene=scene, settings=settings,
                                     rng=np.random.default_rng(seed))
                reader.start(lambda reads: None, lambda message: report.problem(message))
                lines = reader.describe()
                reader.stop()
                report.ok(f"reader {reader_url} connected")
                for line in lines:
                    report.info(line)
            except RlsarError as exc:
                report.problem(str(exc))
                reader = None
            _flush(report)
        if scan:
            click.echo("scan:")
            if not (track_ok and reader is not None):
                report.problem("test scan skipped: fix the problems above first")
            else:
                scanner = HardwareScanner(track, reader, silence_s=settings.reader.silence_s)
                try:
                    analyse_scan(scanner.scan(scan_line(settings)), report)
                except ScanAborted as exc:
                    report.problem(str(exc))
            _flush(report)
            if report.config:
                click.echo("config lines to use:")
                for line in config_lines(report.config):
                    click.echo(f"  {line}")
    finally:
        if track is not None:
            track.close()
        if emulator is not None:
            emulator.stop()
    if not report.ready:  # one line on stderr and exit status 2, as for any bad input
        raise RigNotReady(f"rig not ready: {report.problems} problem(s)")
    click.echo("rig ready" if reader_url is not None else "track ready (no reader checked)")


def _flush(report) -> None:
    for line in report.lines:
        click.echo(f"  {line}")
    report.lines.clear()
