"""Bags: PointCloud2 of several layouts written by rosbags' own writers (ROS 1, ROS 2 sqlite3, ROS 2 mcap), a
bag written by the official ROS 1 library, VelodyneScan bags, and every way a bag can be wrong."""

import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest

from conftest import run_lopf, shared
from lopf.errors import SourceError
from lopf.io import open_source
from lopf.io.bag import VELODYNE_MSGS
from lopf.io.pcap import write_pcap
from lopf.io.writers import pointcloud2_message, write_frames
from lopf.types import Frame

F32, U16, U32, F64 = 7, 4, 6, 8
RNG = np.random.default_rng(7)


def store_for(fmt):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if fmt == "bag1" else Stores.ROS2_HUMBLE)
    types = {}
    for name, text in VELODYNE_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def open_writer(path: Path, fmt: str):
    if fmt == "bag1":
        from rosbags.rosbag1 import Writer

        return Writer(path)
    from rosbags.rosbag2 import StoragePlugin, Writer

    return Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3)


def write_bag(path: Path, fmt: str, topics: dict[str, list]):
    """topics: name -> [(stamp_ns, msgtype, message)]."""
    store = store_for(fmt)
    serialize = store.serialize_ros1 if fmt == "bag1" else store.serialize_cdr
    with open_writer(path, fmt) as writer:
        for topic, msgs in topics.items():
            conn = writer.add_connection(topic, msgs[0][1], typestore=store)
            for stamp, msgtype, msg in msgs:
                writer.write(conn, stamp, serialize(msg, msgtype))
    return store


def cloud(store, stamp_ns, fields, dtype, values, height=1, row_pad=0, bigendian=False):
    """A PointCloud2 with the given (name, offset, datatype) fields over a numpy dtype with those offsets."""
    T = store.types
    arr = np.zeros(len(values), dtype=dtype)
    for name in dtype.names:
        arr[name] = values[name]
    width = len(values) // height
    rows = arr.tobytes()
    step = dtype.itemsize
    if row_pad:
        rows = b"".join(rows[r * width * step : (r + 1) * width * step] + b"\xab" * row_pad for r in range(height))
    sec, ns = divmod(stamp_ns, 10**9)
    hdr = {"stamp": T["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns), "frame_id": "velodyne"}
    if "seq" in T["std_msgs/msg/Header"].__dataclass_fields__:
        hdr["seq"] = 0
    return T["sensor_msgs/msg/PointCloud2"](
        header=T["std_msgs/msg/Header"](**hdr),
        height=height,
        width=width,
        fields=[T["sensor_msgs/msg/PointField"](name=n, offset=o, datatype=d, count=1) for n, o, d in fields],
        is_bigendian=bigendian,
        point_step=step,
        row_step=width * step + row_pad,
        data=np.frombuffer(rows, np.uint8),
        is_dense=False,
    )


def points_table(n):
    v = np.zeros(
        n,
        dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"), ("intensity", "f8"), ("ring", "u2"), ("time", "f8"), ("t", "u4")],
    )
    v["x"], v["y"], v["z"] = RNG.uniform(-30, 30, (3, n))
    v["intensity"] = RNG.integers(0, 255, n)
    v["ring"] = RNG.integers(0, 16, n)
    v["time"] = np.linspace(-0.1, 0.0, n)
    v["t"] = np.linspace(0, 99_000_000, n).astype(np.uint32)
    return v


LAYOUTS = {
    # the ROS velodyne driver: x y z, 4 bytes padding, intensity, ring, time relative to the stamp
    "velodyne": (
        [("x", 0, F32), ("y", 4, F32), ("z", 8, F32), ("intensity", 16, F32), ("ring", 20, U16), ("time", 24, F32)],
        np.dtype(
            {
                "names": ["x", "y", "z", "intensity", "ring", "time"],
                "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<f4"],
                "offsets": [0, 4, 8, 16, 20, 24],
                "itemsize": 32,
            }
        ),
        {},
    ),
    # an Ouster driver: organised 16 × N, t in ns, NaN for no return, rows padded
    "ouster-organised": (
        [("x", 0, F32), ("y", 4, F32), ("z", 8, F32), ("intensity", 16, F32), ("t", 20, U32), ("ring", 26, U16)],
        np.dtype(
            {
                "names": ["x", "y", "z", "intensity", "t", "ring"],
                "formats": ["<f4", "<f4", "<f4", "<f4", "<u4", "<u2"],
                "offsets": [0, 4, 8, 16, 20, 26],
                "itemsize": 48,
            }
        ),
        {"height": 16, "row_pad": 8, "nan": True},
    ),
    # float64 coordinates, big-endian
    "f64-bigendian": (
        [("x", 0, F64), ("y", 8, F64), ("z", 16, F64), ("intensity", 24, F32)],
        np.dtype(
            {
                "names": ["x", "y", "z", "intensity"],
                "formats": [">f8", ">f8", ">f8", ">f4"],
                "offsets": [0, 8, 16, 24],
                "itemsize": 28,
            }
        ),
        {"bigendian": True},
    ),
    "xyz-only": (
        [("x", 0, F32), ("y", 4, F32), ("z", 8, F32)],
        np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4")]),
        {},
    ),
}


@pytest.mark.parametrize("fmt", ["bag1", "bag2", "mcap"])
@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_pointcloud2_layouts(tmp_path: Path, fmt: str, layout: str):
    fields, dtype, opts = LAYOUTS[layout]
    n, stamps = 16 * 200, [1_700_000_000_000_000_000 + k * 100_000_000 for k in range(3)]
    tables = [points_table(n) for _ in stamps]
    if opts.get("nan"):
        for t in tables:
            t["x"][::7] = np.nan
    store = store_for(fmt)
    msgs = [
        (
            s,
            "sensor_msgs/msg/PointCloud2",
            cloud(
                store, s, fields, dtype, t, opts.get("height", 1), opts.get("row_pad", 0), opts.get("bigendian", False)
            ),
        )
        for s, t in zip(stamps, tables, strict=True)
    ]
    bag = tmp_path / ("rec.bag" if fmt == "bag1" else "rec")
    write_bag(bag, fmt, {"/points": msgs})
    src = open_source(bag)
    frames = list(src)
    assert len(frames) == len(src) == 3
    for frame, table, stamp in zip(frames, tables, stamps, strict=True):
        keep = np.isfinite(table["x"])
        assert len(frame) == keep.sum()
        np.testing.assert_allclose(frame.points["x"], table["x"][keep].astype(np.float32), rtol=1e-6)
        if "intensity" in dtype.names:
            np.testing.assert_array_equal(frame.points["intensity"], table["intensity"][keep])
        if "ring" in dtype.names:
            np.testing.assert_array_equal(frame.points["ring"], table["ring"][keep])  # aligned after NaN drop
        if "time" in dtype.names:  # relative float seconds: the stamp moves to the first point
            assert abs(frame.stamp_ns - (stamp - 100_000_000)) < 1000
        elif "t" in dtype.names:
            assert frame.stamp_ns == stamp + int(table["t"][keep].min())
            np.testing.assert_allclose(frame.points["t"], (table["t"][keep] - table["t"][keep].min()) * 1e-9, atol=1e-6)
        else:
            assert frame.stamp_ns == stamp
    assert src.describe()["topic"] == "/points"


def test_bag_written_by_the_official_ros1_library(tmp_path: Path):
    if subprocess.run(
        ["/usr/bin/python3", "-c", "import rosbag, sensor_msgs.point_cloud2"], capture_output=True
    ).returncode:
        pytest.skip("Debian's python3-rosbag and python3-sensor-msgs are not installed (make test installs them)")
    bag = tmp_path / "official.bag"
    script = textwrap.dedent(f"""
        import rosbag, rospy, std_msgs.msg
        from sensor_msgs import point_cloud2
        from sensor_msgs.msg import PointField
        fields = [PointField('x', 0, 7, 1), PointField('y', 4, 7, 1), PointField('z', 8, 7, 1),
                  PointField('intensity', 12, 7, 1), PointField('ring', 16, 4, 1)]
        with rosbag.Bag({str(bag)!r}, 'w') as bag:
            for k in range(4):
                h = std_msgs.msg.Header(seq=k, stamp=rospy.Time(1700000000, k * 100000000), frame_id='velodyne')
                pts = [(i * 0.1, -i * 0.2, 0.5, float(i % 100), i % 16) for i in range(1000 + k)]
                bag.write('/velodyne_points', point_cloud2.create_cloud(h, fields, pts), h.stamp)
                bag.write('/chatter', std_msgs.msg.String(data='hello'), h.stamp)
    """)
    subprocess.run(["/usr/bin/python3", "-c", script], check=True, capture_output=True)
    src = open_source(bag)
    assert src.topic == "/velodyne_points"
    frames = list(src)
    assert [len(f) for f in frames] == [1000, 1001, 1002, 1003]
    assert frames[2].stamp_ns == 1_700_000_000_200_000_000
    f = frames[3].points
    np.testing.assert_allclose(f["y"][:5], [0, -0.2, -0.4, -0.6, -0.8], atol=1e-6)
    assert f["ring"][:18].tolist() == [*range(16), 0, 1]


def velodyne_scans(store, packets, per_scan=76):
    T = store.types
    msgs = []
    for k in range(0, len(packets), per_scan):
        chunk = packets[k : k + per_scan]
        pk = [
            T["velodyne_msgs/msg/VelodynePacket"](
                stamp=T["builtin_interfaces/msg/Time"](sec=s // 10**9, nanosec=s % 10**9),
                data=np.frombuffer(p, np.uint8),
            )
            for s, p in chunk
        ]
        s = chunk[-1][0]
        hdr = {"stamp": T["builtin_interfaces/msg/Time"](sec=s // 10**9, nanosec=s % 10**9), "frame_id": "velodyne"}
        if "seq" in T["std_msgs/msg/Header"].__dataclass_fields__:
            hdr["seq"] = k
        msgs.append(
            (
                s,
                "velodyne_msgs/msg/VelodyneScan",
                T["velodyne_msgs/msg/VelodyneScan"](header=T["std_msgs/msg/Header"](**hdr), packets=pk),
            )
        )
    return msgs


@pytest.mark.parametrize("fmt", ["bag1", "mcap"])
def test_velodyne_scan_bag_equals_the_same_packets_in_a_pcap(tmp_path: Path, fmt: str):
    from test_pcap import vlp16_packets

    packets = vlp16_packets(400)
    pcap = tmp_path / "same.pcap"
    write_pcap(pcap, [(t, 2368, p) for t, p in packets])
    bag = tmp_path / ("scan.bag" if fmt == "bag1" else "scan")
    write_bag(bag, fmt, {"/velodyne_packets": velodyne_scans(store_for(fmt), packets)})
    from_bag, from_pcap = list(open_source(bag)), list(open_source(pcap))
    # a pcap keeps µs, a bag ns
    np.testing.assert_allclose([f.stamp_ns for f in from_bag], [f.stamp_ns for f in from_pcap], rtol=0, atol=1000)
    for a, b in zip(from_bag, from_pcap, strict=True):
        assert np.array_equal(a.points, b.points)


def test_real_velodyne_scan_bag_reads_without_embedded_definitions():
    src = open_source(shared("nebula-vlp16-ros2bag/vlp16_rosbag2"))
    counts = [len(f) for f in src]
    assert len(counts) == 9 and all(14_000 < c < 15_500 for c in counts[:-1])
    assert src.describe()["msgtype"] == "velodyne_msgs/msg/VelodyneScan"


def simple_frames(n=2):
    xyz = RNG.normal(size=(50, 3))
    from lopf.points import make_points

    return [Frame(make_points(xyz, intensity=np.arange(50.0)), stamp_ns=10**18 + k, index=k) for k in range(n)]


def test_topic_selection_errors(tmp_path: Path):
    store = store_for("bag2")
    bag = tmp_path / "two"
    msgs = [(f.stamp_ns, "sensor_msgs/msg/PointCloud2", pointcloud2_message(store, f)) for f in simple_frames()]
    text = [(1, "std_msgs/msg/String", store.types["std_msgs/msg/String"](data="x"))]
    write_bag(bag, "bag2", {"/front/points": msgs, "/rear/points": msgs, "/chatter": text})
    with pytest.raises(SourceError, match="several point-cloud topics: /front/points, /rear/points; choose"):
        open_source(bag)
    assert len(list(open_source(bag, topic="/rear/points"))) == 2
    with pytest.raises(SourceError, match=r"no topic '/points'; point-cloud topics: /front/points, /rear"):
        open_source(bag, topic="/points")
    with pytest.raises(SourceError, match="/chatter carries std_msgs/msg/String, which lopf does not read"):
        open_source(bag, topic="/chatter")
    proc = run_lopf("info", bag, check=False)
    assert proc.returncode == 2 and "--topic" in proc.stderr and str(bag) in proc.stderr


def test_bag_without_point_clouds_real_ouster_bag():
    proc = run_lopf("info", shared("ouster-sdk-ros1-bag/512x10_raw.bag"), check=False)
    assert proc.returncode == 2
    assert "no point-cloud topic" in proc.stderr and "/os_node0/lidar_packets (ouster_ros/msg/PacketMsg)" in proc.stderr


def test_broken_bags(tmp_path: Path):
    empty = tmp_path / "empty.bag"
    empty.write_bytes(b"")
    with pytest.raises(SourceError, match="empty.bag: cannot open bag"):
        open_source(empty)
    good = tmp_path / "good.bag"
    write_frames(simple_frames(3), good)
    cut = tmp_path / "cut.bag"
    cut.write_bytes(good.read_bytes()[:-300])
    with pytest.raises(SourceError, match="cut.bag"):
        list(open_source(cut))
    folder = tmp_path / "not_a_bag"
    folder.mkdir()
    (folder / "x.db3").write_bytes(b"")
    with pytest.raises(SourceError, match="needs its metadata.yaml"):
        open_source(folder / "x.db3")


def test_malformed_cloud_names_the_message(tmp_path: Path):
    store = store_for("bag1")
    msgs = [(f.stamp_ns, "sensor_msgs/msg/PointCloud2", pointcloud2_message(store, f)) for f in simple_frames(3)]
    bad = msgs[1][2]
    msgs[1] = (
        msgs[1][0],
        msgs[1][1],
        type(bad)(
            header=bad.header,
            height=1,
            width=bad.width + 10,
            fields=bad.fields,
            is_bigendian=False,
            point_step=bad.point_step,
            row_step=bad.row_step + 10 * bad.point_step,
            data=bad.data,
            is_dense=True,
        ),
    )
    bag = tmp_path / "bad.bag"
    write_bag(bag, "bag1", {"/points": msgs})
    src = open_source(bag)
    with pytest.raises(SourceError, match=r"bad.bag: message 1 on /points: data holds \d+ bytes, less than"):
        list(src)
