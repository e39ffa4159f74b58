"""Frame-file readers on files written here by open3d and numpy, and on the real files in ../shared/data."""

from pathlib import Path

import numpy as np
import pytest

from conftest import shared
from lopf.errors import SourceError
from lopf.io import open_source
from lopf.io.folder import stamp_from_name
from lopf.io.frame_files import read_frame_file
from lopf.io.pcd import lzf_decompress, read_pcd, write_pcd
from lopf.points import make_points


def o3d_cloud(n=500, seed=0):
    import open3d as o3d

    rng = np.random.default_rng(seed)
    xyz = rng.uniform(-20, 20, (n, 3)).astype(np.float32)
    intensity = rng.uniform(0, 255, (n, 1)).astype(np.float32)
    ring = rng.integers(0, 16, (n, 1)).astype(np.uint16)
    pc = o3d.t.geometry.PointCloud()
    pc.point.positions = o3d.core.Tensor(xyz)
    pc.point.intensity = o3d.core.Tensor(intensity)
    pc.point.ring = o3d.core.Tensor(ring)
    return pc, xyz, intensity[:, 0], ring[:, 0]


@pytest.mark.parametrize(
    "ascii_, compressed", [(True, False), (False, False), (False, True)], ids=["ascii", "binary", "binary_compressed"]
)
def test_pcd_written_by_open3d(tmp_path: Path, ascii_: bool, compressed: bool):
    import open3d as o3d

    pc, xyz, intensity, ring = o3d_cloud()
    path = tmp_path / "frame.pcd"
    assert o3d.t.io.write_point_cloud(str(path), pc, write_ascii=ascii_, compressed=compressed)
    if compressed:
        assert b"binary_compressed" in path.read_bytes()[:400]
    raw = read_pcd(path)
    np.testing.assert_allclose(np.stack([raw["x"], raw["y"], raw["z"]], 1), xyz, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(raw["intensity"], intensity, rtol=1e-5, atol=1e-4)
    assert raw["ring"].tolist() == ring.tolist()


def test_pcd_write_read_round_trip_keeps_every_field(tmp_path: Path):
    pts = make_points(
        np.random.default_rng(1).normal(size=(100, 3)),
        intensity=np.arange(100.0),
        ring=np.arange(100) % 16,
        t=np.linspace(0, 0.1, 100),
        instance=np.arange(100, dtype=np.int32),
    )
    path = tmp_path / "x.pcd"
    write_pcd(path, pts)
    back = read_pcd(path)
    assert back.dtype.names == pts.dtype.names
    for name in pts.dtype.names:
        np.testing.assert_array_equal(back[name], pts[name])


def test_pcd_with_width_zero_header_real_nebula_file():
    folder = shared("nebula-vlp16-ros2bag/vlp16_pcd")
    path = sorted(folder.glob("*.pcd"))[0]
    assert b"WIDTH 0" in path.read_bytes()[:400]
    raw = read_pcd(path)
    assert 14_000 < len(raw) < 15_000
    assert {"x", "y", "z", "intensity", "ring", "time_stamp"} <= set(raw.dtype.names)
    src = open_source(folder)
    frame = next(iter(src))
    assert frame.stamp_ns // 10**9 == 1673400472 and frame.points["ring"].max() <= 15
    assert frame.points["t"].min() == 0 and frame.points["t"].max() < 0.11


def test_pcd_that_lies_about_its_size(tmp_path: Path):
    pts = make_points(np.ones((10, 3)))
    path = tmp_path / "short.pcd"
    write_pcd(path, pts)
    data = path.read_bytes()
    path.write_bytes(data.replace(b"POINTS 10", b"POINTS 50"))
    with pytest.raises(SourceError, match=r"short.pcd: header promises 50 points \(600 bytes\) but only 120"):
        read_pcd(path)
    path.write_bytes(data[:-7])
    with pytest.raises(SourceError, match="short.pcd: header promises 10 points"):
        read_pcd(path)


@pytest.mark.parametrize(
    "content, needle",
    [
        (b"", "no DATA line"),
        (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nPOINTS 1\nDATA binary\n", "3 FIELDS but 2 SIZE"),
        (b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F Q\nPOINTS 1\nDATA binary\n", "TYPE Q SIZE 4"),
        (b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA binary_compressed\n\x01\x00", "cut short"),
        (b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 2\nDATA ascii\n1 2 3\n", "2 points but the ascii body has 1"),
        (b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA zip\n", "unknown DATA kind"),
    ],
)
def test_broken_pcd_files(tmp_path: Path, content: bytes, needle: str):
    path = tmp_path / "bad.pcd"
    path.write_bytes(content)
    with pytest.raises(SourceError, match=needle) as err:
        read_pcd(path)
    assert str(path) in str(err.value)


def test_lzf_rejects_corrupt_data():
    with pytest.raises(ValueError):
        lzf_decompress(b"\xe0\xff\x10", 20)
    assert lzf_decompress(b"\x02abc\x20\x02", 6) == b"abcabc"
    assert lzf_decompress(b"\x00a\x40\x00", 5) == b"aaaaa"  # an overlapping back reference


@pytest.mark.parametrize("ascii_", [False, True], ids=["binary", "ascii"])
def test_ply_written_by_open3d(tmp_path: Path, ascii_: bool):
    import open3d as o3d

    pc, xyz, intensity, ring = o3d_cloud(300)
    path = tmp_path / "frame.ply"
    assert o3d.t.io.write_point_cloud(str(path), pc, write_ascii=ascii_)
    raw = read_frame_file(path)
    np.testing.assert_allclose(np.stack([raw["x"], raw["y"], raw["z"]], 1), xyz, rtol=1e-5, atol=1e-5)
    assert raw["ring"].tolist() == ring.tolist()


def test_real_argoverse_ply_mixed_types():
    path = shared("argoverse1-sweep-ply/d60558d2-d1aa-34ee-a902-e061e346e02a__PC_315971347819783000.ply")
    frame = next(iter(open_source(path)))
    assert len(frame) == 91_083
    assert frame.points["ring"].max() == 31 and frame.points["intensity"].max() <= 255
    assert frame.stamp_ns == 315971347819783000


@pytest.mark.parametrize("shape, dtype", [((50, 3), np.float32), ((50, 4), np.float64), ((50, 4), np.float32)])
def test_npy_arrays(tmp_path: Path, shape, dtype):
    arr = np.random.default_rng(2).normal(size=shape).astype(dtype)
    path = tmp_path / "f.npy"
    np.save(path, arr)
    frame = next(iter(open_source(path)))
    np.testing.assert_allclose(frame.xyz, arr[:, :3].astype(np.float32))
    assert ("intensity" in frame.points.dtype.names) == (shape[1] == 4)


def test_npy_of_wrong_shape(tmp_path: Path):
    path = tmp_path / "f.npy"
    np.save(path, np.zeros((10, 7)))
    with pytest.raises(SourceError, match=r"f.npy: expected an N×3 or N×4 float array, got shape \(10, 7\)"):
        next(iter(open_source(path)))


def test_kitti_and_nuscenes_bin_real_files():
    kitti = open_source(shared("kitti-object-openpcdet-pr653/training/velodyne"))
    assert [len(f) for f in kitti] == [115_384, 120_268, 125_086]
    nus = shared("nuscenes-mini-frame-mmdet3d/n015-2018-07-24-11-22-45+0800__LIDAR_TOP__1532402927647951.pcd.bin")
    frame = next(iter(open_source(nus)))
    assert len(frame) == 34_688 and frame.points["ring"].max() == 31
    assert frame.stamp_ns == 1532402927647951000


def test_bin_whose_size_is_not_whole_points(tmp_path: Path):
    path = tmp_path / "000000.bin"
    path.write_bytes(b"\x00" * 18)
    with pytest.raises(SourceError, match="18 bytes is not a whole number of 4×float32 points"):
        next(iter(open_source(path)))


def test_folder_is_sorted_by_name_and_stamped_by_rate_or_names(tmp_path: Path):
    for name in ("frame10", "frame2", "frame1"):
        np.save(tmp_path / f"{name}.npy", np.full((3, 3), float(name[5:]), np.float32))
    (tmp_path / "README.txt").write_text("not a frame")
    src = open_source(tmp_path, config=None)
    frames = list(src)
    assert [f.name for f in frames] == ["frame1.npy", "frame2.npy", "frame10.npy"]
    assert [f.stamp_ns for f in frames] == [0, 100_000_000, 200_000_000]
    assert [f.index for f in list(src.frames(start=1))] == [1, 2]
    stamped = tmp_path / "stamped"
    stamped.mkdir()
    for s in ("1673400472.538", "1673400472.638"):
        np.save(stamped / f"{s}.npy", np.zeros((1, 3), np.float32))
    assert [f.stamp_ns for f in open_source(stamped)] == [1673400472_538_000_000, 1673400472_638_000_000]


@pytest.mark.parametrize(
    "name, stamp",
    [
        ("1673400472437610688.pcd", 1673400472437610688),
        ("1673400472437610.pcd", 1673400472437610000),
        ("1673400472437.pcd", 1673400472437000000),
        ("1673400472.pcd", 1673400472000000000),
        ("scan_1673400472.25.pcd", 1673400472250000000),
        ("000123.pcd", None),
        ("frame.pcd", None),
    ],
)
def test_stamp_from_name(name, stamp):
    assert stamp_from_name(name) == stamp


def test_folder_errors(tmp_path: Path):
    with pytest.raises(SourceError, match="no point files"):
        open_source(tmp_path)
    np.save(tmp_path / "a.npy", np.zeros((1, 3), np.float32))
    (tmp_path / "b.bin").write_bytes(b"\x00" * 16)
    with pytest.raises(SourceError, match=r"several formats \(1 npy, 1 kitti-bin\)|several formats \(1 kitti-bin"):
        open_source(tmp_path)
    assert len(open_source(tmp_path, kind="npy")) == 1
