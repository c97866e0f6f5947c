"""Importers: peers' recordings (DonkeyCar tubs, ROS bags, LeRobot datasets) -> runs (via ingest).

Each importer first plans (reads and checks the source, picks the run's name) and then writes:
`plan_donkeycar(tub, runs_dir)` -> [PlannedRun, ...] (one per session), `plan_rosbag(bag,
runs_dir)` -> PlannedRun, `plan_lerobot(dataset, runs_dir)` -> [PlannedRun, ...] (one per
episode); `PlannedRun.write(progress)` -> IngestReport. ROS bags need the
optional extra `import` (rosbags; pyarrow and PyAV for LeRobot), loaded only when a source is
opened.
"""

from multinet.importers.common import LinearMap, RunExistsError, SourceError
from multinet.importers.donkeycar import DonkeyOptions, plan_donkeycar, read_tub
from multinet.importers.lerobot import FeatureMap, LeRobotOptions, plan_lerobot
from multinet.importers.plan import PlannedRun
from multinet.importers.rosbag import RosbagOptions, TopicMap, list_topics, plan_rosbag

__all__ = [
    "DonkeyOptions",
    "FeatureMap",
    "LeRobotOptions",
    "LinearMap",
    "PlannedRun",
    "RosbagOptions",
    "RunExistsError",
    "SourceError",
    "TopicMap",
    "list_topics",
    "plan_donkeycar",
    "plan_lerobot",
    "plan_rosbag",
    "read_tub",
]
