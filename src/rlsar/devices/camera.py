"""A RealSense depth camera on the carriage, its cloud accumulated along the antenna's path.

pyrealsense2 is an optional extra (``pip install 'rlsar[camera]'``; on Linux
it also needs Debian's ``libusb-1.0-0``). Frames come from a live camera
through a ``pyrealsense2.pipeline``, or from any callable that returns a
depth frame (tests feed synthetic frames through ``rs.software_device``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from rlsar.config import CameraConfig
from rlsar.errors import ReaderError, optional_import


def _realsense() -> Any:
    return optional_import("pyrealsense2", "the RealSense camera")


def camera_to_world(points: np.ndarray, antenna_xyz: tuple[float, float, float],
                    camera: CameraConfig) -> np.ndarray:
    """Camera-frame points (x right, y down the image, z out of the lens) to the world frame.

    The camera looks straight down with the image's top toward world +y, so
    camera x is world x, camera y is world −y and camera z is world −z.
    """
    origin = np.array(antenna_xyz) + (camera.offset_x_m, camera.offset_y_m, camera.offset_z_m)
    return origin + points * np.array([1.0, -1.0, -1.0])


def voxel_downsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """One point (the first) per cubic voxel of side ``voxel_m``."""
    if points.shape[0] == 0:
        return points
    keys = np.floor(points / voxel_m).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return points[np.sort(first)]


class CloudAccumulator:
    """Builds the store's point cloud from depth frames taken at antenna positions.

    Args:
        camera: mounting offset and cloud resolution.
        antenna_z: height of the antenna plane [m].
        frames: a callable returning one depth frame; ``None`` opens the first
            RealSense camera attached.
    """

    def __init__(self, camera: CameraConfig, antenna_z: float,
                 frames: Callable[[], Any] | None = None) -> None:
        self.rs = _realsense()
        self.camera = camera
        self.antenna_z = antenna_z
        self._pipeline = None
        if frames is None:
            self._pipeline = self.rs.pipeline()
            config = self.rs.config()
            config.enable_stream(self.rs.stream.depth)
            try:
                self._pipeline.start(config)
            except RuntimeError as exc:
                raise ReaderError(f"no RealSense camera could be started ({exc})") from None
            frames = lambda: self._pipeline.wait_for_frames().get_depth_frame()  # noqa: E731
        self._frames = frames
        self._pc = self.rs.pointcloud()
        self.points = np.zeros((0, 3))

    def capture(self, antenna_xy: tuple[float, float]) -> np.ndarray:
        """Take one depth frame where the antenna is now and add it to the cloud."""
        depth = self._frames()
        raw = np.asanyarray(self._pc.calculate(depth).get_vertices()).view(np.float32)
        pts = raw.reshape(-1, 3).astype(np.float64)
        pts = pts[(pts[:, 2] > 0) & (pts[:, 2] <= self.camera.max_depth_m)]
        world = camera_to_world(pts, (antenna_xy[0], antenna_xy[1], self.antenna_z), self.camera)
        self.points = voxel_downsample(np.vstack([self.points, world]), self.camera.voxel_m)
        return world

    def close(self) -> None:
        """Stop the camera."""
        if self._pipeline is not None:
            self._pipeline.stop()
