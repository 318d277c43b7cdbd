"""The ``rlsar`` command (SPEC.md "Commands").

Every expected failure becomes one line on standard error,
``rlsar: error: <what and where>``, and exit status 2; nothing is half-written.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click

from rlsar.config import load_settings
from rlsar.errors import RlsarError
from rlsar.records import ScanLog, read_feedback, read_reads, write_json

EXIT_BAD_INPUT = 2


def _outputs_options(fn):  # noqa: ANN001, ANN202 - a click decorator
    """--twin, --twin-live and --db, shared by every session command."""
    fn = click.option("--db", "db_path", type=click.Path(path_type=Path),
                      help="inventory database (default: $RLSAR_DB or ~/.local/share/rlsar)")(fn)
    fn = click.option("--no-db", is_flag=True, help="do not write the inventory")(fn)
    fn = click.option("--camera", is_flag=True,
                      help="build the twin's cloud from a RealSense camera (extra: camera)")(fn)
    fn = click.option("--cloud", "cloud_path", type=click.Path(path_type=Path),
                      help="the store's point cloud for the twin, a PLY file")(fn)
    fn = click.option("--twin-live", is_flag=True, help="stream the twin to a web viewer")(fn)
    fn = click.option("--twin", "twin_path", type=click.Path(path_type=Path),
                      help="save the digital twin as a rerun .rrd file")(fn)
    return fn


class _Outputs:
    """The twin and the inventory of one session command, as listeners."""

    def __init__(self, settings, scene, *, twin_path, twin_live, db_path, no_db,  # noqa: ANN001
                 command: str, planner: str | None = None, source: str | None = None,
                 cloud_path: Path | None = None, camera: bool = False) -> None:
        self.listeners: list = []
        self.twin = None
        self.inventory = None
        self.run_id = None
        if twin_path is not None or twin_live:
            from rlsar.twin import Twin, read_ply

            cloud = read_ply(cloud_path) if cloud_path is not None else None
            accumulator = None
            if camera:
                from rlsar.devices.camera import CloudAccumulator

                accumulator = CloudAccumulator(settings.camera, settings.track.antenna_z)
            self.twin = Twin(settings, scene, path=twin_path, live=twin_live, cloud=cloud,
                             camera=accumulator, name=f"rlsar {command}")
            self.listeners.append(self.twin)
        if not no_db:
            from rlsar.config import settings_to_dict
            from rlsar.inventory import Inventory, InventoryRecorder

            self.inventory = Inventory(db_path)
            self.run_id = self.inventory.start_run(command, planner=planner, source=source,
                                                   settings=settings_to_dict(settings))
            self.listeners.append(InventoryRecorder(self.inventory, self.run_id))

    def finish(self, estimates, distance_m=None, all_converged=None) -> list[str]:  # noqa: ANN001
        moved: list[str] = []
        if self.inventory is not None:
            moved = self.inventory.finish_run(self.run_id, estimates, total_distance_m=distance_m,
                                              all_converged=all_converged)
            self.inventory.close()
        if self.twin is not None:
            self.twin.close()
        return moved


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
@_outputs_options
def localize(measurements: Path, feedback: Path, config_path: Path | None,
             targets: str | None, json_out: str, twin_path: Path | None, twin_live: bool,
             cloud_path: Path | None, camera: bool, no_db: bool, db_path: Path | None) -> None:
    """Localize every target tag in recorded logs (thesis §3.2)."""
    settings = load_settings(config_path)
    target_list = _targets(targets)
    log = ScanLog(read_feedback(feedback), read_reads(measurements))
    outputs = _Outputs(settings, None, twin_path=twin_path, twin_live=twin_live, db_path=db_path,
                       no_db=no_db, command="localize", source=str(measurements),
                       cloud_path=cloud_path, camera=camera)
    _localize_offline(log, settings, target_list, outputs, json_out)


def _localize_offline(log: ScanLog, settings, targets, outputs, json_out: str) -> None:  # noqa: ANN001
    """One localization of a whole recorded log, shown to the twin and the inventory as one scan."""
    import numpy as np

    from rlsar.sar.localizer import Localizer
    from rlsar.session import StepEvent

    localizer = Localizer(settings, targets)
    estimates = localizer.update(log)
    path = tuple(zip(log.feedback.x.tolist(), log.feedback.y.tolist(), strict=True))
    length = float(np.hypot(np.diff(log.feedback.x), np.diff(log.feedback.y)).sum())
    event = StepEvent(0, (), path, log, tuple(estimates), length, length)
    for listener in outputs.listeners:
        listener(event)
    outputs.finish(estimates)
    write_json({"tags": [e.to_json() for e in estimates],
                "unplaced_reads": localizer.unplaced_reads}, json_out)
    if json_out != "-":
        done = sum(e.converged for e in estimates)
        click.echo(f"localized {len(estimates)} tags ({done} converged), "
                   f"{localizer.unplaced_reads} reads outside the feedback span", err=True)


def _open_track(url: str, settings):  # noqa: ANN001, ANN202
    """A connected GrblTrack; ``emulator[?scale=N]`` starts the built-in grbl emulator."""
    from urllib.parse import parse_qs, urlparse

    from rlsar.devices.grbl import GrblTrack

    emulator = None
    if url.startswith("emulator"):
        from rlsar.devices.grbl_emulator import GrblEmulator

        scale = float(parse_qs(urlparse(url).query).get("scale", ["1"])[0])
        emulator = GrblEmulator(time_scale=scale).start()
        url = emulator.port_url
    track = GrblTrack(url, settings.track)
    track.connect()
    return track, emulator


def _local_scanner(track_url: str, reader_url: str, scene, settings, seed: int,  # noqa: ANN001
                   record: Path | None):  # noqa: ANN202
    import numpy as np

    from rlsar.devices.readers import open_reader
    from rlsar.devices.scanner import HardwareScanner

    reader = open_reader(reader_url, scene=scene, settings=settings,
                         rng=np.random.default_rng(seed))
    track, emulator = _open_track(track_url, settings)
    return HardwareScanner(track, reader, record=record), track, emulator


@cli.command()
@click.option("--track", "track_url", required=True,
              help="grbl port: serial:///dev/ttyACM0?baud=115200, a pyserial URL, or emulator")
@click.option("--reader", "reader_url", required=True, help="sim, tmr:///dev/…, or llrp://host")
@click.option("--scene", "scene_path", help="scene for --reader sim")
@click.option("--config", "config_path", default="calibrated", show_default=True)
@click.option("--bind", default="tcp://127.0.0.1:5555", show_default=True)
@click.option("--keys", "keys_dir", type=click.Path(path_type=Path),
              help="CurveZMQ key folder (rlsar keys); required beyond loopback")
@click.option("--record", type=click.Path(path_type=Path), help="folder for every row, on the edge")
@click.option("--seed", default=0, type=int, help="seed of the sim reader")
@click.option("--max-scans", type=int, help="exit after this many scans (tests)")
def edge(track_url: str, reader_url: str, scene_path: str | None, config_path: str, bind: str,
         keys_dir: Path | None, record: Path | None, seed: int, max_scans: int | None) -> None:
    """The edge agent: drives the track and the reader for a server over ZeroMQ."""
    from rlsar.devices.edge import EdgeAgent
    from rlsar.experiments.episode import load_scene
    from rlsar.sim.scene import settings_for_scene

    settings = load_settings(config_path)
    scene = load_scene(scene_path) if scene_path else None
    if scene is not None:
        settings = settings_for_scene(settings, scene)
    scanner, track, emulator = _local_scanner(track_url, reader_url, scene, settings, seed, record)
    agent = EdgeAgent(scanner, bind, keys=keys_dir,
                      track_bounds={"x": list(settings.track.x), "y": list(settings.track.y)})
    click.echo(f"rlsar edge: serving on {bind}", err=True)
    try:
        agent.serve(max_requests=max_scans)
    except KeyboardInterrupt:
        pass
    finally:
        agent.close()
        track.close()
        if emulator is not None:
            emulator.stop()


@cli.command()
@click.option("--edge", "edge_url", help="the edge agent, tcp://HOST:5555")
@click.option("--keys", "keys_dir", type=click.Path(path_type=Path), help="CurveZMQ key folder")
@click.option("--track", "track_url", help="a local grbl port (instead of --edge)")
@click.option("--reader", "reader_url", help="a local reader (with --track)")
@click.option("--scene", "scene_path", help="scene: the sim reader's tags, and truth for errors")
@click.option("--planner", default="greedy", show_default=True)
@click.option("--targets", help="comma-separated target EPCs (default: every EPC seen)")
@click.option("--max-steps", default=20, show_default=True, type=click.IntRange(min=0))
@click.option("--record", type=click.Path(path_type=Path), help="folder for every row, as it arrives")
@click.option("--config", "config_path", default="calibrated", show_default=True)
@click.option("--seed", default=0, type=int)
@click.option("--timeout", "timeout_s", default=5.0, show_default=True, help="edge silence [s]")
@click.option("--json", "json_out", required=True)
@_outputs_options
def run(edge_url: str | None, keys_dir: Path | None, track_url: str | None,
        reader_url: str | None, scene_path: str | None, planner: str, targets: str | None,
        max_steps: int, record: Path | None, config_path: str, seed: int, timeout_s: float,
        json_out: str, twin_path: Path | None, twin_live: bool, cloud_path: Path | None,
        camera: bool, no_db: bool, db_path: Path | None) -> None:
    """The closed loop on real hardware, through an edge agent or with local devices."""
    import numpy as np

    from rlsar.experiments.episode import Episode, load_scene
    from rlsar.planning.registry import make_planner
    from rlsar.session import Session
    from rlsar.sim.scene import settings_for_scene

    if (edge_url is None) == (track_url is None):
        raise click.UsageError("give either --edge or --track with --reader")
    if track_url is not None and reader_url is None:
        raise click.UsageError("--track needs --reader")
    settings = load_settings(config_path)
    scene = load_scene(scene_path) if scene_path else None
    if scene is not None:
        settings = settings_for_scene(settings, scene)
    chosen = make_planner(planner)
    target_list = _targets(targets) or (scene.epcs if scene is not None else None)
    closers = []
    if edge_url is not None:
        from rlsar.devices.edge import EdgeScanner

        scanner = EdgeScanner(edge_url, keys=keys_dir, timeout_s=timeout_s, record=record)
        closers.append(scanner.close)
    else:
        scanner, track, emulator = _local_scanner(track_url, reader_url, scene, settings, seed,
                                                  record)
        closers.append(track.close)
        if emulator is not None:
            closers.append(emulator.stop)
    outputs = _Outputs(settings, scene, twin_path=twin_path, twin_live=twin_live, db_path=db_path,
                       no_db=no_db, command="run", planner=planner, source=edge_url or track_url,
                       cloud_path=cloud_path, camera=camera)
    session = Session(scanner, settings, targets=target_list, max_steps=max_steps,
                      listeners=[_echo_progress, *outputs.listeners])
    try:
        result = session.run(chosen, rng=np.random.default_rng(seed))
    finally:
        outputs.finish(session.estimates, session.distance_m, session.all_converged)
        for close in closers:
            close()
    if scene is not None:
        data = Episode(planner, seed, scene, settings, result).to_json()
    else:
        data = {"planner": planner, "seed": seed, "steps": result.steps,
                "total_distance_m": round(result.distance_m, 6),
                "all_converged": result.all_converged,
                "tags": [e.to_json() for e in result.estimates]}
    write_json(data, json_out)


@cli.command()
@click.argument("directory", type=click.Path(path_type=Path))
@click.option("--config", "config_path", default="calibrated", show_default=True)
@click.option("--targets", help="comma-separated target EPCs (default: every EPC seen)")
@click.option("--json", "json_out", required=True)
@_outputs_options
def replay(directory: Path, config_path: str, targets: str | None, json_out: str,
           twin_path: Path | None, twin_live: bool, cloud_path: Path | None, camera: bool,
           no_db: bool, db_path: Path | None) -> None:
    """Re-localize a recorded session (a --record folder) offline."""
    from rlsar.records import read_scan_dir, read_scene

    settings = load_settings(config_path)
    log = read_scan_dir(directory)
    scene = read_scene(directory / "scene.json") if (directory / "scene.json").exists() else None
    target_list = _targets(targets) or (scene.epcs if scene is not None else None)
    outputs = _Outputs(settings, scene, twin_path=twin_path, twin_live=twin_live, db_path=db_path,
                       no_db=no_db, command="replay", source=str(directory),
                       cloud_path=cloud_path, camera=camera)
    _localize_offline(log, settings, target_list, outputs, json_out)


@cli.command()
@click.argument("directory", type=click.Path(path_type=Path))
def keys(directory: Path) -> None:
    """Create CurveZMQ keys for an edge and its server in DIRECTORY."""
    from rlsar.devices.edge import make_keys

    made = make_keys(directory)
    click.echo(f"edge (server) secret: {made['server']}  — keep on the edge, with authorized/")
    click.echo(f"client secret: {made['client']} and server.key — copy to the server")


@cli.group()
def inventory() -> None:
    """The inventory map: runs, tags and their estimates over time."""


_DB_OPTION = click.option("--db", "db_path", type=click.Path(path_type=Path),
                          help="inventory database (default: $RLSAR_DB or ~/.local/share/rlsar)")


@inventory.command("list")
@_DB_OPTION
def inventory_list(db_path: Path | None) -> None:
    """Every known tag, its latest converged position, and whether it moved."""
    from rlsar.inventory import Inventory

    inv = Inventory(db_path)
    click.echo(f"{'EPC':<26}{'x':>7}{'y':>7}{'z':>7}  {'moved':<6}converged at")
    for t in inv.tags():
        pos = ["-" if v is None else f"{v:.2f}" for v in (t.x, t.y, t.z)]
        when = "-" if t.converged_at is None else time.strftime(
            "%Y-%m-%d %H:%M:%S", time.localtime(t.converged_at))
        click.echo(f"{t.epc:<26}{pos[0]:>7}{pos[1]:>7}{pos[2]:>7}  "
                   f"{'MOVED' if t.moved else '':<6}{when}")
    inv.close()


@inventory.command("show")
@click.argument("epc")
@_DB_OPTION
def inventory_show(epc: str, db_path: Path | None) -> None:
    """The estimate history of one tag."""
    from rlsar.inventory import Inventory

    inv = Inventory(db_path)
    rows = inv.history(epc)
    inv.close()
    if not rows:
        raise click.BadParameter(f"no tag {epc} in the inventory", param_hint="EPC")
    click.echo(f"{'run':>4}{'step':>5}{'x':>7}{'y':>7}{'z':>7}{'cx':>6}{'cy':>6}{'cz':>6}"
               f"{'dop':>8}{'reads':>8}  converged")
    for r in rows:
        f = ["-" if r[k] is None else f"{r[k]:.2f}" for k in ("x", "y", "z", "cx", "cy", "cz")]
        dop = "-" if r["dop"] is None else f"{r['dop']:.3f}"
        click.echo(f"{r['run_id']:>4}{r['step']:>5}{f[0]:>7}{f[1]:>7}{f[2]:>7}{f[3]:>6}{f[4]:>6}"
                   f"{f[5]:>6}{dop:>8}{r['reads']:>8}  {'yes' if r['converged'] else 'no'}")


@inventory.command("export")
@click.option("--csv", "csv_out", required=True, help="CSV path, or - for stdout")
@_DB_OPTION
def inventory_export(csv_out: str, db_path: Path | None) -> None:
    """Every stored estimate as CSV."""
    from rlsar.inventory import Inventory

    inv = Inventory(db_path)
    n = inv.export_csv(csv_out)
    inv.close()
    if csv_out != "-":
        click.echo(f"wrote {n} estimates to {csv_out}", err=True)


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
@_outputs_options
def simulate(scene_path: str, planner: str, seed: int, max_steps: int, record: Path | None,
             config_path: str, json_out: str, quiet: bool, twin_path: Path | None,
             twin_live: bool, cloud_path: Path | None, camera: bool, no_db: bool,
             db_path: Path | None) -> None:
    """One closed-loop localization episode in the simulator (thesis §4.2)."""
    from rlsar.experiments.episode import load_scene, run_episode
    from rlsar.planning.registry import make_planner
    from rlsar.sim.scene import check_scene_in_region, settings_for_scene

    settings = load_settings(config_path)
    scene = load_scene(scene_path)
    make_planner(planner)  # an unknown name fails before anything runs
    scene_settings = settings_for_scene(settings, scene)
    check_scene_in_region(scene, scene_settings, str(scene_path))
    outputs = _Outputs(scene_settings, scene, twin_path=twin_path, twin_live=twin_live,
                       db_path=db_path, no_db=no_db, command="simulate", planner=planner,
                       source=str(scene_path), cloud_path=cloud_path, camera=camera)
    listeners = ([] if quiet else [_echo_progress]) + outputs.listeners
    episode = run_episode(scene, settings, planner, seed, max_steps=max_steps,
                          listeners=listeners, record=record)
    moved = outputs.finish(episode.result.estimates, episode.result.distance_m,
                           episode.result.all_converged)
    if moved and not quiet:
        click.echo(f"moved since the last run: {', '.join(moved)}", err=True)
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
    from rlsar.sim.scene import settings_for_scene

    settings = load_settings(config_path)
    scene = load_scene("store")
    click.echo(f"rlsar demo: thesis store scene, {len(scene.tags)} tags, planner {planner}, "
               f"seed {seed}", err=True)
    outputs = _Outputs(settings_for_scene(settings, scene), scene, twin_path=out / "twin.rrd",
                       twin_live=False, db_path=out / "inventory.sqlite", no_db=False,
                       command="demo", planner=planner, source="store")
    episode = run_episode(scene, settings, planner, seed,
                          listeners=[_echo_progress, *outputs.listeners], record=out / "recording")
    outputs.finish(episode.result.estimates, episode.result.distance_m,
                   episode.result.all_converged)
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
    click.echo(f"wrote {out}/result.json, map.png, twin.rrd (open with: rerun {out}/twin.rrd), "
               f"inventory.sqlite and recording/")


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
