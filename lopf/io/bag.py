"""ROS 1 (.bag) and ROS 2 (sqlite3, mcap) bags of sensor_msgs/PointCloud2 or velodyne_msgs/VelodyneScan.

Read with rosbags, no ROS needed. The topic is the one asked for, or the bag's only point-cloud topic.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path

from lopf.errors import SourceError
from lopf.io.base import Source
from lopf.io.pointcloud2 import cloud_to_array
from lopf.io.velodyne import PacketDecoder, Rotation, assemble, decode_range, packet_problem
from lopf.points import standardize
from lopf.sensors import VLP16, Sensor
from lopf.types import Frame

log = logging.getLogger(__name__)

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
VELODYNE_SCAN = "velodyne_msgs/msg/VelodyneScan"
SUPPORTED = (POINTCLOUD2, VELODYNE_SCAN)

# velodyne_msgs is not among ROS's standard messages; ROS 2 bags before format 5 carry no definitions.
VELODYNE_MSGS = {
    "velodyne_msgs/msg/VelodynePacket": "builtin_interfaces/Time stamp\nuint8[1206] data\n",
    "velodyne_msgs/msg/VelodyneScan": "std_msgs/Header header\nvelodyne_msgs/VelodynePacket[] packets\n",
}


def bag_paths(path: Path) -> tuple[list[Path], bool]:
    """(paths for rosbags' AnyReader, is ROS 2) of a .bag file, a ROS 2 bag folder, or a file inside one."""
    if path.is_file() and path.suffix == ".bag":
        return [path], False
    folder = path if path.is_dir() else path.parent
    if (folder / "metadata.yaml").is_file():
        return [folder], True
    if path.suffix in (".db3", ".mcap") or path.is_dir():
        raise SourceError(f"{path}: a ROS 2 bag needs its metadata.yaml beside the storage file; none in {folder}")
    raise SourceError(f"{path}: not a ROS bag (a .bag file or a ROS 2 bag folder)")


def default_typestore():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for name, text in VELODYNE_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


class BagSource(Source):
    kind = "bag"

    def __init__(self, path: Path, topic: str | None = None, sensor: Sensor | None = None, return_mode: str = "both"):
        super().__init__(path)
        from rosbags.highlevel import AnyReader

        if not self.path.exists():
            raise SourceError(f"{self.path}: no such file or folder")
        paths, self.ros2 = bag_paths(self.path)
        try:
            self.reader = AnyReader(paths, default_typestore=default_typestore())
            self.reader.open()
        except Exception as err:  # rosbags raises several unrelated types for unreadable files
            raise SourceError(f"{self.path}: cannot open bag: {err}") from None
        self.topics = {c.topic: c.msgtype for c in self.reader.connections}
        self.topic = self._choose_topic(topic)
        self.msgtype = self.topics[self.topic]
        self.connections = [c for c in self.reader.connections if c.topic == self.topic]
        self.decoder = PacketDecoder(sensor or VLP16, return_mode) if self.msgtype == VELODYNE_SCAN else None
        self._n_rotations: int | None = None

    def _choose_topic(self, topic: str | None) -> str:
        clouds = sorted(t for t, m in self.topics.items() if m in SUPPORTED)
        listing = ", ".join(f"{t} ({m})" for t, m in sorted(self.topics.items())) or "none"
        if topic is not None:
            if topic not in self.topics:
                raise SourceError(
                    f"{self.path}: no topic {topic!r}; point-cloud topics: "
                    f"{', '.join(clouds) or 'none'} (all topics: {listing})"
                )
            if self.topics[topic] not in SUPPORTED:
                raise SourceError(
                    f"{self.path}: topic {topic} carries {self.topics[topic]}, which lopf does not "
                    f"read (it reads {' and '.join(SUPPORTED)})"
                )
            return topic
        if not clouds:
            raise SourceError(f"{self.path}: no point-cloud topic ({' or '.join(SUPPORTED)}); topics: {listing}")
        if len(clouds) > 1:
            raise SourceError(f"{self.path}: several point-cloud topics: {', '.join(clouds)}; choose one with --topic")
        return clouds[0]

    def _messages(self, start: int = 0) -> Iterator[tuple[int, int, object]]:
        """(message index, bag time ns, message) on the topic; messages before `start` are not deserialised."""
        try:
            for i, (conn, t_ns, raw) in enumerate(self.reader.messages(connections=self.connections)):
                if i < start:
                    continue
                try:
                    msg = self.reader.deserialize(raw, conn.msgtype)
                except Exception as err:
                    raise SourceError(
                        f"{self.path}: message {i} on {self.topic}: cannot deserialise {conn.msgtype}: {err}"
                    ) from None
                yield i, t_ns, msg
        except SourceError:
            raise
        except Exception as err:
            raise SourceError(f"{self.path}: cannot read messages on {self.topic}: {err}") from None

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        if self.msgtype == VELODYNE_SCAN:
            return decode_range(self.rotations(), self.decoder, start, stop)
        return self._clouds(start, stop)

    def _clouds(self, start: int, stop: int | None) -> Iterator[Frame]:
        for i, t_ns, msg in self._messages(start):
            if stop is not None and i >= stop:
                return
            stamp = msg.header.stamp
            stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec or t_ns
            try:
                points, stamp_ns = standardize(cloud_to_array(msg), stamp_ns)
            except ValueError as err:
                raise SourceError(f"{self.path}: message {i} on {self.topic}: {err}") from None
            yield Frame(
                points=points,
                stamp_ns=stamp_ns,
                index=i,
                frame_id=msg.header.frame_id or "lidar",
                name=f"{self.topic}#{i}",
            )

    def rotations(self) -> Iterator[Rotation]:
        def payloads():
            for i, _, msg in self._messages():
                for k, packet in enumerate(msg.packets):
                    payload = packet.data.tobytes()
                    problem = packet_problem(payload)
                    if problem:
                        self.count_skip("malformed data packets")
                        log.debug("%s: message %d packet %d: %s", self.path, i, k, problem)
                        continue
                    yield payload, packet.stamp.sec * 1_000_000_000 + packet.stamp.nanosec

        n = 0
        for rot in assemble(payloads()):
            n += 1
            yield rot
        self._n_rotations = n

    @property
    def n_frames(self) -> int:
        if self.msgtype == POINTCLOUD2:
            return sum(c.msgcount for c in self.connections)
        if self._n_rotations is None:
            for _ in self.rotations():
                pass
        return self._n_rotations

    def describe(self) -> dict:
        info = super().describe()
        info.update(
            format="ROS 2 bag" if self.ros2 else "ROS 1 bag",
            topic=self.topic,
            msgtype=self.msgtype,
            messages=sum(c.msgcount for c in self.connections),
            topics=[{"topic": t, "type": m} for t, m in sorted(self.topics.items())],
        )
        if self.decoder is not None:
            info["sensor"] = self.decoder.sensor.name
        else:
            first = next(self._messages(), None)
            if first is not None:
                info["fields"] = [f.name for f in first[2].fields]
        return info

    def close(self) -> None:
        if getattr(self, "reader", None) is not None and self.reader.stack is not None:
            self.reader.close()
