"""The LeRobot dataset layout (codebase v2.1 and v3.0): the one description import and export share.

A LeRobot dataset is a folder: `meta/info.json` (codebase version, fps, features, path templates),
per-frame values in parquet files, camera frames in mp4 files (or PNG bytes in the parquet), and
episode and task tables. v2.1 keeps one parquet and one mp4 per episode and lists episodes in
`meta/episodes.jsonl`; v3.0 packs many episodes per file and lists them in
`meta/episodes/chunk-*/file-*.parquet`, each with its rows (`dataset_from_index`..`to_index`) and
its stretch of each video (`videos/KEY/from_timestamp`..`to_timestamp`).

What multinet writes into a dataset (and reads back first when it finds it): both steer and motor
as `observation.state` and `action`, element names `steer` and `motor` in the exports' [-1, 1],
each feature's `info` stating it (`range`: element name -> [lo, hi]; `units`: in words); the
cameras as `observation.images.left` / `.right`; the behavioral mode as the task;
`intervention` (1 where a human corrected the network, LeRobot's HG-DAgger convention) and
`operation_mode` (the operation mode's index, so expert and autonomous driving stay apart).
"""

from __future__ import annotations

SUPPORTED_VERSIONS = ("v2.1", "v3.0")
WRITTEN_VERSION = "v3.0"

INFO = "meta/info.json"
STATS = "meta/stats.json"
# v3.0
TASKS_PARQUET = "meta/tasks.parquet"
EPISODES_GLOB = "meta/episodes/chunk-*/file-*.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
# v2.1
EPISODES_JSONL = "meta/episodes.jsonl"
TASKS_JSONL = "meta/tasks.jsonl"
EPISODES_STATS_JSONL = "meta/episodes_stats.jsonl"
DATA_PATH_V21 = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
VIDEO_PATH_V21 = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"

CHUNKS_SIZE = 1000  # LeRobot's default: files per chunk folder
DATA_FILES_SIZE_MB = 100
VIDEO_FILES_SIZE_MB = 200

# Columns every LeRobot data file has besides the dataset's own features.
INDEX_COLUMNS = ("timestamp", "frame_index", "episode_index", "index", "task_index")

STATE, ACTION = "observation.state", "action"
CAMERAS = {"left": "observation.images.left", "right": "observation.images.right"}
CONTROL_NAMES = ("steer", "motor")  # element names of state and action
# A feature's `info` keys with its elements' units: {"range": {"steer": [-1, 1], ...}, "units":
# {"steer": "-1 full left, ..."}}. multinet writes them; an importer takes a stated range as given.
RANGE_KEY, UNITS_KEY = "range", "units"
# What multinet wrote before it stated units (robot_type multinet_car): [0, 1], the run's own.
LEGACY_ROBOT_TYPE, LEGACY_RANGE = "multinet_car", (0.0, 1.0)
INTERVENTION = "intervention"
OPERATION_MODE = "operation_mode"

# Element (or scalar feature) names a control is found by, when --steer / --motor are not given.
STEER_WORDS = ("steer", "steering", "angle", "steering_angle", "user/angle")
MOTOR_WORDS = ("motor", "throttle", "user/throttle")
INTERVENTION_NAMES = (INTERVENTION, "is_intervention", "complementary_info.is_intervention")

__all__ = [
    "ACTION", "CAMERAS", "CHUNKS_SIZE", "CONTROL_NAMES", "DATA_FILES_SIZE_MB", "DATA_PATH",
    "DATA_PATH_V21", "VIDEO_PATH_V21",
    "EPISODES_GLOB", "EPISODES_JSONL", "EPISODES_PATH", "EPISODES_STATS_JSONL", "INDEX_COLUMNS",
    "INFO", "INTERVENTION", "INTERVENTION_NAMES", "LEGACY_RANGE", "LEGACY_ROBOT_TYPE",
    "MOTOR_WORDS", "OPERATION_MODE", "RANGE_KEY", "STATE", "UNITS_KEY",
    "STATS", "STEER_WORDS", "SUPPORTED_VERSIONS", "TASKS_JSONL", "TASKS_PARQUET",
    "VIDEO_FILES_SIZE_MB", "VIDEO_PATH", "WRITTEN_VERSION",
]
