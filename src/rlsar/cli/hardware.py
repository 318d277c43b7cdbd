"""Hardware commands: the edge agent, the closed loop on a real track, CurveZMQ keys."""

from __future__ import annotations

from pathlib import Path

import click

from rlsar.cli.common import (
    SessionOutputs,
    abort_reason,
    cli,
    fan_out_options,
    fanned_localizer,
    max_steps_option,
    output_file,
    output_folder,
    output_options,
    parse_targets,
)
from rlsar.config import load_settings
from rlsar.errors import RlsarError
from rlsar.records import write_json


def echo_notice(message: str) -> None:
    """Print what the track says while a scan goes on (a hold, a feed override), once each."""
    click.echo(f"rlsar: {message}", err=True)


def stop_on_sigterm() -> None:
    """Make SIGTERM (systemd's stop, a plain ``kill``) unwind like Ctrl-C, so the track is held.

    By default Python dies at once on SIGTERM, leaving grbl to fly the move it holds.
    """
    import signal

    def unwind(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, unwind)


def flight_line(start: tuple[float, float], moves, label: str) -> str:
    """What a scan is about to fly: its length and its time at the moves' speeds."""
    from rlsar.records import path_length_m

    points = [start, *[(m.x, m.y) for m in moves]]
    seconds = sum(path_length_m([a, b]) / (m.speed_mm_min / 60_000.0)
                  for a, b, m in zip(points, points[1:], moves, strict=False))
    speeds = sorted({m.speed_mm_min for m in moves})
    speed = f"{speeds[0]:g} mm/min" if len(speeds) == 1 else f"{speeds[0]:g}–{speeds[-1]:g} mm/min"
    return (f"{label}: {path_length_m(points):.2f} m to fly, about {_minutes(seconds)} at {speed}"
            f" (the first result comes when it ends)")


def _minutes(seconds: float) -> str:
    return f"{int(seconds // 60)} min {int(round(seconds % 60)):02d} s"


class RunClock:
    """Progress lines for a run on hardware: each scan's line with the time since the start."""

    def __init__(self) -> None:
        import time

        self.started = time.monotonic()

    def echo(self, event) -> None:
        """Print the scan's progress line with the elapsed time, on standard error."""
        import time

        from rlsar.experiments.episode import progress_line

        line = progress_line(event.step, event.distance_m, event.estimates)
        click.echo(f"{line}  elapsed {_minutes(time.monotonic() - self.started)}", err=True)


def _open_track(url: str, settings, on_notice=echo_notice):
    """A connected GrblTrack; ``emulator[?scale=N]`` starts the built-in grbl emulator."""
    from urllib.parse import parse_qs, urlparse

    from rlsar.devices.grbl import GrblTrack

    emulator = None
    if url.startswith("emulator"):
        from rlsar.devices.grbl_emulator import GrblEmulator

        scale = float(parse_qs(urlparse(url).query).get("scale", ["1"])[0])
        emulator = GrblEmulator(time_scale=scale).start()
        url = emulator.port_url
    track = GrblTrack(url, settings.track, on_notice=on_notice)
    try:
        track.connect()
    except BaseException:  # the port is freed, so that someone can fix the board at a terminal
        track.close()
        if emulator is not None:
            emulator.stop()
        raise
    return track, emulator


def _local_scanner(track_url: str, reader_url: str, scene, settings, seed: int,
                   record: Path | None, on_notice=echo_notice):
    import numpy as np

    from rlsar.devices.reader_urls import open_reader
    from rlsar.devices.scanner import HardwareScanner

    reader = open_reader(reader_url, scene=scene, settings=settings,
                         rng=np.random.default_rng(seed))
    track, emulator = _open_track(track_url, settings, on_notice)
    scanner = HardwareScanner(track, reader, record=record, silence_s=settings.reader.silence_s)
    return scanner, track, emulator


@cli.command()
@click.option("--track", "track_url", required=True,
              help="grbl port: serial:///dev/ttyACM0?baud=115200, a pyserial URL, or emulator")
@click.option("--reader", "reader_url", required=True, help="sim, tmr:///dev/…, or llrp://host")
@click.option("--scene", "scene_path", help="scene for --reader sim")
@click.option("--config", "config_path", default="calibrated", show_default=True,
              help="TOML settings, or a built-in name (calibrated, realistic, thesis)")
@click.option("--bind", default="tcp://127.0.0.1:5555", show_default=True,
              help="ZeroMQ endpoint to serve on (beyond loopback needs --keys)")
@click.option("--keys", "keys_dir", type=click.Path(path_type=Path),
              help="CurveZMQ key folder (rlsar keys); required beyond loopback")
@click.option("--record", type=click.Path(path_type=Path), callback=output_folder,
              help="folder for every row, on the edge")
@click.option("--seed", default=0, show_default=True, type=int, help="seed of the sim reader")
@click.option("--max-scans", type=int, help="exit after this many scans (tests)")
def edge(track_url: str, reader_url: str, scene_path: str | None, config_path: str, bind: str,
         keys_dir: Path | None, record: Path | None, seed: int, max_scans: int | None) -> None:
    """The edge agent: drives the track and the reader for a server over ZeroMQ."""
    import queue

    from rlsar.devices.edge import EdgeAgent
    from rlsar.sim.scene import load_scene, settings_on_a_real_track

    stop_on_sigterm()
    settings = load_settings(config_path)
    scene = load_scene(scene_path) if scene_path else None
    if scene is not None:  # the configuration bounds the real track, whatever the scene says
        settings = settings_on_a_real_track(settings, scene)
    notices: queue.SimpleQueue = queue.SimpleQueue()

    def tell(message: str) -> None:  # on the edge's own stderr, and on to the server
        echo_notice(message)
        notices.put(message)

    if keys_dir is not None:
        from rlsar.devices.edge_keys import require_private

        require_private(keys_dir / "server.key_secret")
    import numpy as np

    from rlsar.devices.reader_urls import open_reader
    from rlsar.devices.scanner import HardwareScanner

    # a reader URL that cannot work is refused now; a board or reader that fails is reported
    reader = open_reader(reader_url, scene=scene, settings=settings, rng=np.random.default_rng(seed))
    opened: list = []  # the (track, emulator) in use

    def open_scanner() -> HardwareScanner:
        track, emulator = _open_track(track_url, settings, tell)
        opened.append((track, emulator))
        return HardwareScanner(track, reader, record=record, silence_s=settings.reader.silence_s)

    import time

    scanner, fault, started = None, None, time.monotonic()
    try:
        scanner = open_scanner()
    except RlsarError as exc:
        fault = str(exc)
        click.echo(f"rlsar edge: cannot scan: {fault}; serving anyway, so that the server can say "
                   f"so (the track is tried again at each hello)", err=True)
    agent = EdgeAgent(scanner, bind, keys=keys_dir, notices=notices, lease_s=settings.edge.lease_s,
                      fault=fault, reopen=open_scanner, failed_in_s=time.monotonic() - started,
                      track_bounds={"x": list(settings.track.x), "y": list(settings.track.y),
                                    "min_speed_mm_min": settings.track.min_speed_mm_min})
    click.echo(f"rlsar edge: serving on {bind}", err=True)
    try:
        agent.serve(max_requests=max_scans)
    except KeyboardInterrupt:
        pass
    finally:
        agent.close()
        for track, emulator in opened:
            track.close()
            if emulator is not None:
                emulator.stop()


@cli.command()
@click.option("--edge", "edge_url", help="the edge agent, tcp://HOST:5555")
@click.option("--keys", "keys_dir", type=click.Path(path_type=Path), help="CurveZMQ key folder")
@click.option("--track", "track_url", help="a local grbl port (instead of --edge)")
@click.option("--reader", "reader_url", help="a local reader (with --track)")
@click.option("--scene", "scene_path", help="scene: the sim reader's tags, and truth for errors")
@click.option("--planner", default="greedy", show_default=True,
              help="planner: ppo (the shipped policy; ppo:POLICY.zip for another), greedy, "
                   "lookahead, random, spiral (hindsight and hindsight-distance need the simulator)")
@click.option("--targets", help="comma-separated target EPCs (default: every EPC seen)")
@max_steps_option()
@click.option("--record", type=click.Path(path_type=Path), callback=output_folder,
              help="folder for every row, as it arrives")
@click.option("--config", "config_path", default="calibrated", show_default=True,
              help="TOML settings, or a built-in name (calibrated, realistic, thesis)")
@click.option("--seed", default=0, show_default=True, type=int, help="random seed of the planner")
@click.option("--timeout", "timeout_s", default=5.0, show_default=True,
              help="give up after the edge is silent this long [s]")
@click.option("--json", "json_out", required=True, callback=output_file,
              help="output JSON path, or - for stdout")
@click.option("--quiet", is_flag=True, help="no progress lines (faults and notices still print)")
@fan_out_options
@output_options
def run(edge_url: str | None, keys_dir: Path | None, track_url: str | None,
        reader_url: str | None, scene_path: str | None, planner: str, targets: str | None,
        max_steps: int, record: Path | None, config_path: str, seed: int, timeout_s: float,
        json_out: str, quiet: bool, fan_out: int, ray_address: str | None,
        twin_path: Path | None, twin_live: bool,
        cloud_path: Path | None, camera: bool, no_db: bool, db_path: str | None) -> None:
    """The closed loop on real hardware, through an edge agent or with local devices."""
    import numpy as np

    from rlsar.experiments.episode import Episode
    from rlsar.paths import tau_init
    from rlsar.planner import SessionAwarePlanner
    from rlsar.planning.registry import make_planner
    from rlsar.session import Session
    from rlsar.sim.scene import load_scene, settings_on_a_real_track

    if (edge_url is None) == (track_url is None):
        raise click.UsageError("give either --edge or --track with --reader")
    stop_on_sigterm()
    if track_url is not None and reader_url is None:
        raise click.UsageError("--track needs --reader")
    settings = load_settings(config_path)
    scene = load_scene(scene_path) if scene_path else None
    if scene is not None:  # the configuration bounds the real track, whatever the scene says
        settings = settings_on_a_real_track(settings, scene)
    chosen = make_planner(planner)
    if isinstance(chosen, SessionAwarePlanner) and getattr(chosen, "simulation_only", True):
        raise click.BadParameter(f"{planner}: knows the scene and the reader's randomness, so it runs "
                                 f"in the simulator only (rlsar simulate, rlsar evaluate)",
                                 param_hint="--planner")
    target_list = parse_targets(targets) or (scene.epcs if scene is not None else None)
    if record is not None:  # the recording keeps the settings that localize it as this run did
        from rlsar.records import write_settings

        record.mkdir(parents=True, exist_ok=True)
        write_settings(record, settings, f"rlsar run, --config {config_path}")
    localizer = fanned_localizer(settings, target_list, fan_out, ray_address)  # before the rig
    closers = [] if localizer is None else [localizer.close]
    if edge_url is not None:
        from rlsar.devices.edge_client import EdgeScanner

        scanner = EdgeScanner(edge_url, keys=keys_dir, timeout_s=timeout_s, record=record,
                              on_status=echo_notice)
        closers.append(scanner.close)
    else:
        scanner, track, emulator = _local_scanner(track_url, reader_url, scene, settings, seed,
                                                  record)
        closers.append(track.close)
        if emulator is not None:
            closers.append(emulator.stop)
    outputs = SessionOutputs(settings, scene, twin_path=twin_path, twin_live=twin_live, db_path=db_path,
                       no_db=no_db, command="run", planner=planner, source=edge_url or track_url,
                       cloud_path=cloud_path, camera=camera)
    clock = RunClock()
    if not quiet:
        click.echo(f"rlsar: {flight_line(scanner.position, tau_init(settings.track), 'tau_init')}",
                   err=True)
    session = Session(scanner, settings, targets=target_list, max_steps=max_steps,
                      listeners=[*([] if quiet else [clock.echo]), *outputs.listeners],
                      localizer=localizer)
    aborted = None
    try:
        result = session.run(chosen, rng=np.random.default_rng(seed))
    except BaseException as exc:  # a fault or Ctrl-C: the run is recorded as ended early, with why
        aborted = abort_reason(exc)
        raise
    finally:
        outputs.finish(session.estimates, session.distance_m, session.all_converged, aborted)
        for close in closers:
            close()
    if scene is not None:
        data = Episode(planner, seed, scene, settings, result).to_json()
    else:
        data = {"planner": planner, "seed": seed, "steps": result.steps,
                "total_distance_m": round(result.distance_m, 6),
                "all_converged": result.all_converged,
                "tags": [e.to_json() for e in result.estimates]}
    data.update(outputs.extras())
    write_json(data, json_out)


@cli.command()
@click.argument("directory", type=click.Path(path_type=Path))
@click.option("--force", is_flag=True, help="replace keys that exist already")
def keys(directory: Path, force: bool) -> None:
    """Create CurveZMQ keys for an edge and its server in DIRECTORY (secrets owner-only)."""
    from rlsar.devices.edge_keys import make_keys

    made = make_keys(directory, force=force)
    if "tightened" in made:
        click.echo(f"rlsar: {made['tightened']}", err=True)
    click.echo(f"edge (server) secret: {made['server']}  — keep on the edge, with authorized/")
    click.echo(f"client secret: {made['client']} and server.key — copy to the server")


