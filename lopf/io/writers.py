"""Writing frames: a PCD folder (one binary PCD per frame, named by its stamp), or a ROS 1 / ROS 2 bag of
sensor_msgs/PointCloud2. Nothing existing is overwritten."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from lopf.errors import SourceError
from lopf.io.pcd import write_pcd
from lopf.io.pointcloud2 import array_to_cloud_fields
from lopf.types import Frame

OUTPUT_FORMATS = ("pcd", "bag1", "bag2", "mcap")


def output_format(out: Path) -> str:
    """By OUT's suffix: .bag -> ROS 1 bag; .db3 -> ROS 2 sqlite3 bag; .mcap -> ROS 2 mcap bag; else PCD folder."""
    return {".bag": "bag1", ".db3": "bag2", ".mcap": "mcap"}.get(out.suffix.lower(), "pcd")


def bag_folder(out: Path, fmt: str) -> Path:
    """A ROS 2 bag is a folder: `run.mcap` names the folder `run/` holding `run.mcap`."""
    return out.with_suffix("") if out.suffix.lower() in (".db3", ".mcap") else out


def write_frames(frames: Iterable[Frame], out: Path, fmt: str | None = None, topic: str = "/points") -> int:
    """Write every frame; returns how many. Refuses an output that exists (a folder only when not empty)."""
    fmt = fmt or output_format(out)
    if fmt not in OUTPUT_FORMATS:
        raise SourceError(f"unknown output format {fmt!r}; known: {', '.join(OUTPUT_FORMATS)}")
    target = bag_folder(out, fmt) if fmt in ("bag2", "mcap") else out
    if target.exists() and (target.is_file() or any(target.iterdir())):
        raise SourceError(f"{target}: exists already; lopf never overwrites (choose a new name)")
    if fmt == "pcd":
        return _write_pcd_folder(frames, target)
    return _write_bag(frames, target, fmt, topic)


def _write_pcd_folder(frames: Iterable[Frame], folder: Path) -> int:
    folder.mkdir(parents=True, exist_ok=True)
    n = 0
    for frame in frames:
        write_pcd(folder / f"{frame.stamp_ns:019d}.pcd", frame.points)
        n += 1
    return n


def _write_bag(frames: Iterable[Frame], path: Path, fmt: str, topic: str) -> int:
    from rosbags.typesys import Stores, get_typestore

    if fmt == "bag1":
        from rosbags.rosbag1 import Writer

        store = get_typestore(Stores.ROS1_NOETIC)
        writer = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        store = get_typestore(Stores.ROS2_HUMBLE)
        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        if path.exists():
            path.rmdir()  # an empty folder: rosbags creates it itself
        writer = Writer(path, version=9, storage_plugin=plugin)
    serialize = store.serialize_ros1 if fmt == "bag1" else store.serialize_cdr
    n = 0
    with writer:
        conn = writer.add_connection(topic, "sensor_msgs/msg/PointCloud2", typestore=store)
        for frame in frames:
            msg = pointcloud2_message(store, frame)
            writer.write(conn, frame.stamp_ns, serialize(msg, "sensor_msgs/msg/PointCloud2"))
            n += 1
    return n


def pointcloud2_message(store, frame: Frame, seq: int | None = None):
    """A sensor_msgs/PointCloud2 of the typestore `store` holding the frame's points, unorganised."""
    types = store.types
    Time, Header = types["builtin_interfaces/msg/Time"], types["std_msgs/msg/Header"]
    PointField, PointCloud2 = types["sensor_msgs/msg/PointField"], types["sensor_msgs/msg/PointCloud2"]
    sec, nanosec = divmod(int(frame.stamp_ns), 1_000_000_000)
    header_args = {"stamp": Time(sec=sec, nanosec=nanosec), "frame_id": frame.frame_id}
    if "seq" in Header.__dataclass_fields__:
        header_args["seq"] = frame.index if seq is None else seq
    fields, step, data = array_to_cloud_fields(frame.points)
    return PointCloud2(
        header=Header(**header_args),
        height=1,
        width=len(frame.points),
        fields=[PointField(name=name, offset=off, datatype=dt, count=cnt) for name, off, dt, cnt in fields],
        is_bigendian=False,
        point_step=step,
        row_step=step * len(frame.points),
        data=np.frombuffer(data, dtype=np.uint8),
        is_dense=True,
    )
