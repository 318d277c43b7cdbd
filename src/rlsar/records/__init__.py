"""Measurement, feedback, trajectory and scene records and their files (docs/formats.md).

Tables are numpy columns, one array per column: :class:`Reads` is the
measurement list Λ of thesis eq. 3.3, :class:`Feedback` the position list Ω of
eq. 3.2, and a :class:`ScanLog` holds both for one scan. One module a concern:

- :mod:`~rlsar.records.tables`: the two tables;
- :mod:`~rlsar.records.table_files`: their CSV and Parquet files;
- :mod:`~rlsar.records.files`: atomic writes, JSON files, value checks;
- :mod:`~rlsar.records.trajectory`: basic movements (eq. 3.1) and ``trajectory.json``;
- :mod:`~rlsar.records.scene`: tags, bounds and furniture of ``scene.json``;
- :mod:`~rlsar.records.recording`: a recorded folder and its live appender.
"""

from rlsar.records.files import atomic_path, write_json
from rlsar.records.recording import (
    SETTINGS_FILE,
    LiveRecording,
    LogAppender,
    read_recording,
    read_scan_dir,
    write_scan_dir,
    write_settings,
)
from rlsar.records.scene import (
    FurnitureBox,
    Scene,
    SceneTag,
    read_scene,
    scene_from_dict,
    scene_to_dict,
    write_scene,
)
from rlsar.records.table_files import read_feedback, read_reads, write_feedback, write_reads
from rlsar.records.tables import FEEDBACK_COLUMNS, READ_COLUMNS, Feedback, Reads, ScanLog
from rlsar.records.trajectory import (
    Move,
    Trajectory,
    path_length_m,
    read_trajectory,
    trajectory_to_list,
    write_trajectory,
)

__all__ = [
    "FEEDBACK_COLUMNS", "READ_COLUMNS", "SETTINGS_FILE", "Feedback", "FurnitureBox", "LiveRecording",
    "LogAppender", "Move",
    "Reads", "ScanLog", "Scene", "SceneTag", "Trajectory", "atomic_path", "path_length_m",
    "read_feedback", "read_reads", "read_recording", "read_scan_dir", "read_scene", "read_trajectory",
    "scene_from_dict", "scene_to_dict", "trajectory_to_list", "write_feedback", "write_json",
    "write_reads", "write_scan_dir", "write_scene", "write_settings", "write_trajectory",
]
