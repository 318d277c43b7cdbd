"""The ``rlsar`` command group and what its commands share: outputs, progress, targets."""

from __future__ import annotations

from pathlib import Path

import click

from rlsar.config import DEFAULT_MAX_STEPS
from rlsar.errors import RlsarError

EXIT_BAD_INPUT = 2


db_option = click.option("--db", "db_path",
                         help="inventory: a SQLite file or postgresql://user@host:port/db "
                              "(default: $RLSAR_DB or ~/.local/share/rlsar/inventory.sqlite)")


def max_steps_option(minimum: int = 0):
    """--max-steps: planner steps after τ_init (default: the thesis' 20)."""
    return click.option("--max-steps", default=DEFAULT_MAX_STEPS, show_default=True,
                        type=click.IntRange(min=minimum), help="planner steps after τ_init")


def output_options(fn):
    """--twin, --twin-live and --db, shared by every session command."""
    fn = db_option(fn)
    fn = click.option("--no-db", is_flag=True, help="do not write the inventory")(fn)
    fn = click.option("--camera", is_flag=True,
                      help="build the twin's cloud from a RealSense camera (extra: camera)")(fn)
    fn = click.option("--cloud", "cloud_path", type=click.Path(path_type=Path),
                      help="the store's point cloud for the twin, a PLY file")(fn)
    fn = click.option("--twin-live", is_flag=True, help="stream the twin to a web viewer")(fn)
    fn = click.option("--twin", "twin_path", type=click.Path(path_type=Path),
                      help="save the digital twin as a rerun .rrd file")(fn)
    return fn


def fan_out_options(fn):
    """--fan-out and --ray: the session's tags localized over workers (rlsar.fanout)."""
    fn = click.option("--ray", "ray_address", help="run the --fan-out workers as actors on a Ray "
                                                   "cluster: auto, or HOST:PORT (extra: ray)")(fn)
    return click.option("--fan-out", "fan_out", default=1, show_default=True,
                        type=click.IntRange(min=1),
                        help="worker processes (or Ray actors) that share the tags' localization; "
                             "the same result, for store-sized scenes")(fn)


def fanned_localizer(settings, targets, fan_out: int, ray_address: str | None):
    """The session's localizer when it is fanned out (None: the session makes its own)."""
    if fan_out <= 1 and ray_address is None:
        return None
    from rlsar.fanout import FannedLocalizer

    return FannedLocalizer(settings, targets, fan_out, ray_address=ray_address)


class SessionOutputs:
    """The twin and the inventory of one session command, as listeners."""

    def __init__(self, settings, scene, *, twin_path, twin_live, db_path, no_db,
                 command: str, planner: str | None = None, source: str | None = None,
                 cloud_path: Path | None = None, camera: bool = False) -> None:
        from rlsar.experiments.reference import reference_truth

        self.listeners: list = []
        self.twin = None
        self.inventory = None
        self.run_id = None
        self.reference_truth = reference_truth(settings)  # a bad file is refused before the run
        self.reference_min_coverage = settings.site.reference_min_coverage
        self.reference: dict | None = None  # the reference tags' summary, once finished
        self.region_source = settings.sar.region_source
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
                                                   settings=settings_to_dict(settings),
                                                   store=settings.site.store,
                                                   track=settings.site.track,
                                                   labels=_item_labels(scene),
                                                   furniture=_furniture(scene))
            self.recorder = InventoryRecorder(self.inventory, self.run_id)
            self.listeners.append(self.recorder)

    def extras(self) -> dict:
        """What every session's JSON adds: where the region was fitted, the reference tags."""
        out: dict = {"region_source": self.region_source}
        if self.reference is not None:
            out["reference"] = self.reference
        return out

    def finish(self, estimates, distance_m=None, all_converged=None,
               aborted: str | None = None) -> list[str]:
        """Close the run in the inventory and the twin; returns the EPCs flagged as moved.

        ``aborted`` says why the run ended early (it is recorded so, not as done). With
        ``[site] reference_tags``, says how the reference tags fared (:attr:`reference`).
        """
        from rlsar.experiments.reference import reference_lines, reference_report

        self.reference = reference_report(estimates, self.reference_truth)
        for line in reference_lines(self.reference, self.reference_min_coverage):
            click.echo(line, err=True)
        moved: list[str] = []
        if self.inventory is not None:
            from rlsar.inventory.recorder import FLUSH_WAIT_S
            waiting = len(self.recorder.pending)
            error = None if self.recorder.flush(FLUSH_WAIT_S if waiting else 0.0) else \
                f"{self.recorder.error} ({len(self.recorder.pending)} of the run's scans not written)"
            if waiting and error is None:
                click.echo(f"rlsar: the inventory is back: {waiting} scans written late", err=True)
            if self.recorder.dropped:
                click.echo(f"rlsar: warning: the inventory was away so long that the "
                           f"{self.recorder.dropped} oldest of the scans waiting for it were given "
                           f"up to bound the memory (each tag's newest estimate was kept)", err=True)
            if error is None:
                try:
                    moved = self.inventory.finish_run(self.run_id, estimates,
                                                      total_distance_m=distance_m,
                                                      all_converged=all_converged, aborted=aborted)
                except RlsarError as exc:
                    error = str(exc)
            if error is not None:  # the session's result still stands and is still written
                click.echo(f"rlsar: warning: inventory not updated: {error}", err=True)
            self.inventory.close()
        if self.twin is not None:
            self.twin.close()
        return moved


def abort_reason(exc: BaseException) -> str:
    """Why a session ended early, in one line, as the inventory records it."""
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted (Ctrl-C or SIGTERM)"
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0]


def _item_labels(scene) -> dict[str, str]:
    """What each tagged item is, from a scene's ``items`` (the store scene has them)."""
    items = scene.extra.get("items") if scene is not None else None
    if not isinstance(items, dict):
        return {}
    return {str(k): str(v) for k, v in items.items() if isinstance(v, str)}


def _furniture(scene) -> list[dict]:
    """The scene's furniture boxes, as the inventory keeps them for the map."""
    from rlsar.records.scene import furniture_to_dict

    return [furniture_to_dict(b) for b in scene.furniture] if scene is not None else []


def _blocked_by_a_file(path: Path) -> Path | None:
    """The first existing part of ``path``'s folders that is not a folder, if any."""
    for parent in reversed(path.parents):
        if parent.exists() and not parent.is_dir():
            return parent
    return None


def output_file(ctx, param, value):
    """A --json PATH (or -) that can be written, checked before the run spends any time."""
    if value is None or value == "-":
        return value
    path = Path(value)
    if path.is_dir():
        raise click.BadParameter(f"{value}: is a folder; give a file name", param=param)
    blocker = _blocked_by_a_file(path)
    if blocker is not None:
        raise click.BadParameter(f"{value}: {blocker} is a file, not a folder", param=param)
    return value


def output_folder(ctx, param, value):
    """A --record or --out folder that can be made, checked before the run spends any time."""
    if value is None:
        return value
    path = Path(value)
    if path.exists() and not path.is_dir():
        raise click.BadParameter(f"{value}: is a file; give a folder", param=param)
    blocker = _blocked_by_a_file(path)
    if blocker is not None:
        raise click.BadParameter(f"{value}: {blocker} is a file, not a folder", param=param)
    return value


def parse_targets(value: str | None) -> list[str] | None:
    """The EPCs of a ``--targets`` list (``None`` when not given)."""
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


def one_line(text: str) -> str:
    """A message squeezed onto one line."""
    return " ".join(text.split())


def echo_progress(event) -> None:
    """Print one progress line per scan on standard error."""
    from rlsar.experiments.episode import progress_line

    click.echo(progress_line(event.step, event.distance_m, event.estimates), err=True)


