"""The digital twin of thesis chapter 7, in rerun: estimates as ellipsoids over a point cloud.

A :class:`Twin` is a session listener. Each scan becomes one step on the
``step`` timeline (and the distance so far on ``distance_m``), so the viewer
scrubs through the convergence: the antenna and the path it has flown, and
every tag as an ellipsoid centred on its estimate with half-sizes
(c_x, c_y, c_z)/2, green once converged, red before, labelled with its EPC.
Static entities: the track bounds, the localization region, the
environment's point cloud and, in simulation, the true tag positions.

Entity paths: ``world/track``, ``world/region``, ``world/cloud``,
``world/truth``, ``world/antenna``, ``world/path``, ``world/tags``, and
``world/camera_cloud`` when a live depth camera builds the environment.
"""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np

from rlsar.config import Settings
from rlsar.devices.camera import CloudAccumulator
from rlsar.errors import InputDataError, optional_import
from rlsar.records import Scene
from rlsar.session import StepEvent

CONVERGED_RGB = (46, 160, 67)
OPEN_RGB = (214, 39, 40)
MIN_HALF_SIZE_M = 0.03  # [m] an ellipsoid stays visible when an interval span is 0
CLOUD_SPACING_M = 0.04  # [m] spacing of the synthetic furniture cloud
FURNITURE_RGB = {"shelf": (150, 111, 51), "rack": (120, 120, 140), "sofa": (70, 110, 160)}


def furniture_cloud(scene: Scene, spacing: float = CLOUD_SPACING_M) -> tuple[np.ndarray, np.ndarray]:
    """A synthetic point cloud of the scene's furniture and floor: (points (n, 3), colours (n, 3))."""
    pts, cols = [], []
    track = scene.track or {"x": [0.0, 3.0], "y": [0.0, 2.0]}
    fx = np.arange(track["x"][0], track["x"][1] + 1e-9, spacing * 2)
    fy = np.arange(track["y"][0], track["y"][1] + 1e-9, spacing * 2)
    gx, gy = np.meshgrid(fx, fy, indexing="ij")
    pts.append(np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)]))
    cols.append(np.tile((200, 200, 200), (gx.size, 1)))
    for box in scene.furniture:
        (x0, x1), (y0, y1), (z0, z1) = box.x, box.y, box.z
        levels = box.levels or (z1,)
        xs = np.arange(x0, x1 + 1e-9, spacing)
        ys = np.arange(y0, y1 + 1e-9, spacing)
        zs = np.arange(z0, z1 + 1e-9, spacing)
        faces = []
        for z in levels:  # boards, or the top
            a, b = np.meshgrid(xs, ys, indexing="ij")
            faces.append(np.column_stack([a.ravel(), b.ravel(), np.full(a.size, z)]))
        for x in (x0, x1):  # sides
            a, b = np.meshgrid(ys, zs, indexing="ij")
            faces.append(np.column_stack([np.full(a.size, x), a.ravel(), b.ravel()]))
        a, b = np.meshgrid(xs, zs, indexing="ij")
        faces.append(np.column_stack([a.ravel(), np.full(a.size, y1), b.ravel()]))  # back
        block = np.concatenate(faces)
        pts.append(block)
        cols.append(np.tile(FURNITURE_RGB.get(box.kind, (160, 160, 160)), (len(block), 1)))
    return np.concatenate(pts), np.concatenate(cols).astype(np.uint8)


def read_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Vertices (and colours, if any) of a PLY point cloud, ASCII or binary little-endian."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputDataError(f"{path}: cannot read point cloud ({exc.strerror})") from None
    end = raw.find(b"end_header")
    if not raw.startswith(b"ply") or end < 0:
        raise InputDataError(f"{path}: not a PLY file")
    header = raw[:end].decode("ascii", "replace").splitlines()
    body = raw[raw.index(b"\n", end) + 1:]
    fmt = next((h.split()[1] for h in header if h.startswith("format")), "")
    n, props, in_vertex = 0, [], False
    types = {"float": "<f4", "float32": "<f4", "double": "<f8", "float64": "<f8", "uchar": "u1",
             "uint8": "u1", "int": "<i4", "int32": "<i4", "short": "<i2", "ushort": "<u2"}
    for h in header:
        parts = h.split()
        if parts[:1] == ["element"]:
            in_vertex = parts[1] == "vertex"
            if in_vertex:
                n = int(parts[2])
        elif parts[:1] == ["property"] and in_vertex:
            if parts[1] == "list" or parts[1] not in types:
                raise InputDataError(f"{path}: unsupported vertex property {' '.join(parts[1:])}")
            props.append((parts[2], types[parts[1]]))
    names = [p[0] for p in props]
    if not {"x", "y", "z"} <= set(names):
        raise InputDataError(f"{path}: vertices have no x, y, z")
    if fmt == "ascii":
        table = np.loadtxt(body.decode("ascii").splitlines()[:n], ndmin=2)
        col = {name: table[:, i] for i, name in enumerate(names)}
    elif fmt == "binary_little_endian":
        rec = np.frombuffer(body, dtype=np.dtype(props), count=n)
        col = {name: rec[name] for name in names}
    else:
        raise InputDataError(f"{path}: PLY format {fmt!r} is not supported")
    xyz = np.column_stack([col["x"], col["y"], col["z"]]).astype(np.float64)
    rgb = None
    if {"red", "green", "blue"} <= set(names):
        rgb = np.column_stack([col["red"], col["green"], col["blue"]]).astype(np.uint8)
    return xyz, rgb


class Twin:
    """Writes the twin of a session to an ``.rrd`` file and/or streams it to a viewer.

    Args:
        settings: the session's settings (track and region bounds).
        scene: the simulated scene (furniture cloud and true positions), if any.
        path: ``.rrd`` file to save to.
        live: serve the recording over gRPC and open the web viewer on it.
        cloud: an environment point cloud (points, colours) to use instead of the
            scene's synthetic furniture (a surveyed store's PLY file).
        camera: a live depth camera; after every scan it takes a frame where the
            antenna stopped and the accumulated cloud replaces the static one.
        name: recording name, shown in the viewer.
    """

    def __init__(
        self,
        settings: Settings,
        scene: Scene | None = None,
        *,
        path: str | Path | None = None,
        live: bool = False,
        cloud: tuple[np.ndarray, np.ndarray | None] | None = None,
        camera: CloudAccumulator | None = None,
        name: str = "rlsar",
    ) -> None:
        rr = optional_import("rerun", "the digital twin (--twin, --twin-live)")

        self._rr = rr
        self.settings = settings
        self.rec = rr.RecordingStream("rlsar", recording_id=uuid.uuid4())
        self.rec.send_recording_name(name)
        if path is not None:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(path)
        if live:
            uri = self.rec.serve_grpc()
            rr.serve_web_viewer(connect_to=uri, open_browser=True)
        self._path: list[tuple[float, float, float]] = []
        self.camera = camera
        self._log_static(scene, cloud if camera is None else (np.zeros((0, 3)), None))

    def _log_static(self, scene: Scene | None, cloud) -> None:
        rr, s = self._rr, self.settings
        rec = self.rec
        (x0, x1), (y0, y1), z = s.track.x, s.track.y, s.track.antenna_z
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("world/track", rr.LineStrips3D([[(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z),
                                                 (x0, y0, z)]], colors=[(90, 90, 90)],
                                               radii=0.01), static=True)
        r = s.region
        rec.log("world/region", rr.Boxes3D(
            mins=[(r.x[0], r.y[0], r.z[0])],
            sizes=[(r.x[1] - r.x[0], r.y[1] - r.y[0], max(r.z[1] - r.z[0], 1e-3))],
            colors=[(180, 180, 180)], radii=0.004), static=True)
        if cloud is None and scene is not None:
            cloud = furniture_cloud(scene)
        if cloud is not None and len(cloud[0]):
            points, colours = cloud
            rec.log("world/cloud", rr.Points3D(points, colors=colours, radii=0.008), static=True)
        if scene is not None:
            rec.log("world/truth", rr.Points3D(scene.positions(), labels=scene.epcs,
                                               colors=[(20, 20, 20)], radii=0.02,
                                               show_labels=False), static=True)

    def __call__(self, event: StepEvent) -> None:
        """Log one scan: a new step on the timelines."""
        rr, rec = self._rr, self.rec
        z = self.settings.track.antenna_z
        rec.set_time("step", sequence=event.step)
        rec.set_time("distance_m", duration=event.distance_m)
        start = 0 if not self._path else 1
        self._path += [(float(x), float(y), z) for x, y in event.path[start:]]
        rec.log("world/path", rr.LineStrips3D([self._path], colors=[(76, 114, 176)], radii=0.008))
        rec.log("world/antenna", rr.Points3D([self._path[-1]], colors=[(255, 160, 0)], radii=0.05))
        if self.camera is not None:
            self.camera.capture(self._path[-1][:2])
            rec.log("world/camera_cloud", rr.Points3D(self.camera.points, colors=[(150, 150, 150)],
                                                      radii=0.008))
        located = [e for e in event.estimates if e.position is not None]
        if not located:
            return
        half = [tuple(max(MIN_HALF_SIZE_M, (v / 2 if np.isfinite(v) else 0.5)) for v in e.region)
                for e in located]
        rec.log("world/tags", rr.Ellipsoids3D(
            centers=[e.position for e in located], half_sizes=half,
            colors=[CONVERGED_RGB if e.converged else OPEN_RGB for e in located],
            labels=[e.epc for e in located], line_radii=0.004))

    def close(self) -> None:
        """Flush everything to the file or the viewer."""
        self.rec.flush()
        self.rec.disconnect()
