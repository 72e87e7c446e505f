"""Live ROS 2 traffic into a rosbag2 MCAP bag, as `ros2 bag record` would write it, without ROS 2.

Each sample is stored as it came off the wire (its CDR bytes, encapsulation header included: what
rosbag2 stores), with the message definition of its type from rosbags' type store (Humble's types and
nav2_msgs), at its receive time. Topics are the ones named, or every `rt/` topic of a type pnav knows that
some participant announces (as `ros2 bag record -a`). Readers are best effort (they match any writer),
or reliable and transient local where the writer offers transient local (so a map published before the
capture began is in the bag).

    capture = Ros2Capture(participant, Path("live.mcap"))
    while recording:
        capture.poll()
    capture.close()
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pnav.errors import PnavError
from pnav.ros.ros2 import msgs
from pnav.ros.ros2.dds import Participant, QosProfile, Reader

CAPTURE_DEPTH = 100
TAKE_LIMIT = 1024


class Ros2Capture:
    """Records DDS samples of ROS 2 topics into an MCAP bag (module docstring)."""

    def __init__(self, participant: Participant, path: Path, topics: Sequence[str] | None = None) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        from pnav.agent.bag_inputs import default_typestore

        if path.exists():
            raise PnavError(f"{path} exists", "give a new path for the bag (rosbag2 writes a new folder)")
        self.participant = participant
        self.path = path
        self.topics = None if topics is None else set(topics)
        self.typestore = default_typestore()
        self._writer: Any = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._readers: dict[str, tuple[Reader[Any], Any]] = {}
        self.counts: dict[str, int] = {}
        self.skipped_types: dict[str, str] = {}

    def _discover(self) -> None:
        for publication in self.participant.publications().values():
            topic = publication.ros_topic
            if publication.topic == topic or topic in self._readers:
                continue  # not a ROS topic (rq/, rr/, DDS-only), or recorded already
            if self.topics is not None and topic not in self.topics:
                continue
            message_type = msgs.BY_ROS_NAME.get(publication.ros_type)
            if message_type is None or publication.ros_type not in self.typestore.fielddefs:
                self.skipped_types[topic] = publication.type_name
                continue
            # History is resent to reliable readers only: a transient-local writer gets a reliable reader.
            late_joiner = publication.transient_local
            qos = QosProfile("capture", late_joiner, CAPTURE_DEPTH, transient_local=late_joiner)
            reader = self.participant.reader(publication.topic, message_type, qos)
            connection = self._writer.add_connection(topic, publication.ros_type, typestore=self.typestore)
            self._readers[topic] = (reader, connection)
            self.counts[topic] = 0

    def poll(self) -> int:
        """Finds new topics and writes every sample waiting; returns how many were written."""
        if self._writer is None:
            raise PnavError("the capture is closed", "start a new one")
        self._discover()
        written = 0
        for topic, (reader, connection) in self._readers.items():
            for raw in reader.take_raw(TAKE_LIMIT):
                self._writer.write(connection, time.time_ns(), raw.data)
                self.counts[topic] += 1
                written += 1
        return written

    def close(self) -> None:
        for reader, _ in self._readers.values():
            reader.close()
        self._readers.clear()
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> Ros2Capture:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
