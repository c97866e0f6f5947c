"""Importers: peers' recordings (DonkeyCar tubs, ROS bags) -> multinet runs, via multinet.ingest.

Each importer first plans (reads and checks the source, picks the run's name) and then writes:
`plan_donkeycar(tub, runs_dir)` -> [PlannedRun, ...] (one per session), `plan_rosbag(bag,
runs_dir)` -> PlannedRun; `PlannedRun.write(progress)` -> IngestReport. ROS bags need the
optional extra `import` (rosbags), loaded only when a bag is opened.
"""

from multinet.importers.common import LinearMap, RunExistsError, SourceError
from multinet.importers.donkeycar import DonkeyOptions, plan_donkeycar, read_tub
from multinet.importers.plan import PlannedRun
from multinet.importers.rosbag import RosbagOptions, TopicMap, list_topics, plan_rosbag

__all__ = [
    "DonkeyOptions",
    "LinearMap",
    "PlannedRun",
    "RosbagOptions",
    "RunExistsError",
    "SourceError",
    "TopicMap",
    "list_topics",
    "plan_donkeycar",
    "plan_rosbag",
    "read_tub",
]
