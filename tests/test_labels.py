"""Label readers: every box in the sensor frame, checked against the points it should hold."""

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import shared
from lopf.errors import LabelError
from lopf.io import open_source
from lopf.io.labels import LabelBox, read_labels


def names_of(src):
    return [p.name for p in src.files]


def test_kitti_labels_move_to_the_lidar_frame():
    root = shared("kitti-object-openpcdet-pr653/training")
    src = open_source(root / "velodyne")
    labels = read_labels(root, names_of(src))
    assert labels.format == "kitti" and sorted(labels.frames) == [0, 1, 2]
    inside = {}
    for frame in src:
        for box in labels.get(frame.index).objects:
            inside.setdefault(frame.name, []).append((box.cls, int(box.contains(frame.xyz).sum())))
    # mmdetection3d's and OpenPCDet's own crops of these objects hold 377 (or 383), 70 and 18 points
    assert ("person", 377) in inside["000000.bin"]
    assert ("person", 70) in inside["000005.bin"]
    assert ("cyclist", 18) in inside["000001.bin"]
    assert all(cls != "dontcare" for v in inside.values() for cls, _ in v)


def test_kitti_labels_hold_only_where_the_camera_sees():
    """KITTI labels what its left colour camera sees, less its DontCare regions: the labelled people are in view,
    the scan behind and beside the car is not, nor is a point that projects into a DontCare box (000005 has
    four). The detection metrics leave clusters out of view uncounted: fewer detections, the same people found."""
    from lopf.config import LopfConfig
    from lopf.detection.detector import Detector
    from lopf.eval.detection import DetectionMetrics

    root = shared("kitti-object-openpcdet-pr653/training")
    src = open_source(root / "velodyne")
    labels = read_labels(root, names_of(src))
    frames = list(src)
    for frame in frames:
        lf = labels.get(frame.index)
        xyz = frame.xyz.astype(np.float64)
        seen = lf.in_view(xyz)
        assert not seen[xyz[:, 0] < 0].any(), "behind the car"
        assert 0.1 < seen.mean() < 0.5, "the camera sees about 90 degrees of the 360"
        for box in lf.objects:
            inside = box.contains(xyz)
            assert seen[inside].mean() > 0.9, f"{frame.name}: a labelled {box.cls} out of view"
    view = labels.get(2).view  # frame 000005
    assert len(view.dont_care_px) == 4
    left, top, right, bottom = view.dont_care_px[0]
    pixel = 20.0 * np.array([(left + right) / 2, (top + bottom) / 2, 1.0])  # 20 m deep in the camera
    point = np.linalg.solve(view.velo_to_image[:, :3], pixel - view.velo_to_image[:, 3])
    assert point[0] > 15 and not view.contains(point[None])[0]
    assert view.contains((point + [0.0, 6.0, 0.0])[None])[0], "beside the DontCare box, in view"

    detector = Detector.from_config(LopfConfig())
    kept, everywhere = DetectionMetrics(), DetectionMetrics()
    for frame in frames:
        out = detector.detect(frame.points)
        lf = labels.get(frame.index)
        kept.add(frame.xyz, out.clusters, lf)
        everywhere.add(frame.xyz, out.clusters, type(lf)(lf.frame, lf.objects))
    a, b = kept.summary(), everywhere.summary()
    assert a["detections"] < b["detections"] and a["clusters"] < b["clusters"]
    assert a["people"] == b["people"] == 2 and a["recall"] == b["recall"]


def test_nuscenes_boxes_json_counts_match_num_lidar_pts():
    folder = shared("nuscenes-mini-frame-mmdet3d")
    src = open_source(folder)
    labels = read_labels(folder / "annotations_lidar_frame.json", names_of(src))
    frame = next(iter(src))
    people = [b for b in labels.get(0).objects if b.is_person]
    assert len(people) == 30
    assert all(int(b.contains(frame.xyz).sum()) == b.num_points for b in people)


def box_scene(tmp_path: Path):
    """Three frames of points: a 'person' cloud around (5, 1, 0) moving +0.1 m in x per frame, plus clutter."""
    rng = np.random.default_rng(0)
    for k in range(3):
        person = rng.normal([5 + 0.1 * k, 1.0, 0.0], [0.15, 0.15, 0.4], (300, 3))
        person = person[np.all(np.abs(person - [5 + 0.1 * k, 1.0, 0.0]) < [0.3, 0.3, 0.85], axis=1)]
        clutter = rng.uniform([-20, -20, -1], [-10, -10, 1], (500, 3))
        np.save(tmp_path / f"{k:06d}.npy", np.vstack([person, clutter]).astype(np.float32))
    return open_source(tmp_path)


def test_lopf_jsonl_labels(tmp_path: Path):
    src = box_scene(tmp_path)
    with (tmp_path / "labels.jsonl").open("w") as f:
        for k in range(3):
            f.write(
                json.dumps(
                    {
                        "frame": k,
                        "stamp_ns": k * 100_000_000,
                        "sensor_pose": np.eye(4).tolist(),
                        "objects": [
                            {
                                "id": 1,
                                "class": "person",
                                "center": [5 + 0.1 * k, 1.0, 0.0],
                                "size": [0.6, 0.6, 1.7],
                                "yaw": 0.0,
                                "num_points": None,
                                "target": True,
                            }
                        ],
                    }
                )
                + "\n"
            )
    labels = read_labels(tmp_path / "labels.jsonl", names_of(src))
    for frame in src:
        box = labels.get(frame.index).objects[0]
        assert box.target and box.id == 1
        assert box.contains(frame.xyz).sum() == len(frame) - 500


def test_openpcdet_and_lcas_txt(tmp_path: Path):
    (tmp_path / "points").mkdir()
    src = box_scene(tmp_path / "points")
    pcdet, lcas = tmp_path / "pcdet", tmp_path / "lcas"
    pcdet.mkdir()
    lcas.mkdir()
    for k in range(3):
        x = 5 + 0.1 * k
        (pcdet / f"{k:06d}.txt").write_text(f"{x} 1.0 0.0 0.6 0.6 1.7 0.0 Pedestrian\n-15 -15 0 4 2 1.5 0.3 Car\n")
        (lcas / f"{k:06d}.txt").write_text(f"pedestrian {x} 1.0 0.0 {x - 0.3} 0.7 -0.85 {x + 0.3} 1.3 0.85 0\n")
    for folder, fmt in ((pcdet, "openpcdet"), (lcas, "lcas")):
        labels = read_labels(folder, names_of(src))
        assert labels.format == fmt
        for frame in src:
            people = [b for b in labels.get(frame.index).objects if b.is_person]
            assert len(people) == 1 and people[0].contains(frame.xyz).sum() == len(frame) - 500


def test_box_yaw_is_about_z_from_x():
    box = LabelBox(center_m=np.zeros(3), size_m=np.array([4.0, 1.0, 1.0]), yaw_rad=np.pi / 2, cls="car")
    assert box.contains(np.array([[0.0, 1.9, 0.0], [1.9, 0.0, 0.0]])).tolist() == [True, False]


def test_labels_that_do_not_parse_or_match(tmp_path: Path):
    src = box_scene(tmp_path)
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"frame": 0, "objects": []}\n{"frame": 1, "objects": [{"class": "person"}]}\n')
    with pytest.raises(LabelError, match=r"bad.jsonl: line 2: not a lopf label record \(KeyError"):
        read_labels(bad, names_of(src))
    far = tmp_path / "far.jsonl"
    far.write_text('{"frame": 7, "objects": []}\n')
    with pytest.raises(LabelError, match="no labelled frame matches the recording"):
        read_labels(far, names_of(src))
    txt = tmp_path / "txt"
    txt.mkdir()
    (txt / "000001.txt").write_text("1 2 3\n")
    with pytest.raises(LabelError, match="neither KITTI, L-CAS nor OpenPCDet"):
        read_labels(txt, names_of(src))
    (txt / "000001.txt").write_text("1 2 3 4 5 6 x Pedestrian\n")
    with pytest.raises(LabelError, match=r"000001.txt: line 1: not a openpcdet label"):
        read_labels(txt, names_of(src), fmt="openpcdet")
    (tmp_path / "kitti" / "label_2").mkdir(parents=True)
    with pytest.raises(LabelError, match="need calib/ beside label_2/"):
        read_labels(tmp_path / "kitti", names_of(src))
    # a real calibration and label, then a DontCare line cut short, and a calibration without P2
    real = shared("kitti-object-openpcdet-pr653/training")
    (tmp_path / "kitti" / "calib").mkdir()
    calib = (real / "calib" / "000000.txt").read_text()
    (tmp_path / "kitti" / "calib" / "000001.txt").write_text(calib)
    label = (real / "label_2" / "000000.txt").read_text()
    (tmp_path / "kitti" / "label_2" / "000001.txt").write_text(label + "DontCare -1 -1 -10 606.6\n")
    with pytest.raises(
        LabelError, match=r"000001.txt: line 2: not a kitti label \(a DontCare label without its image box"
    ):
        read_labels(tmp_path / "kitti", names_of(src))
    for sub in ("label_2", "calib"):
        (tmp_path / "kitti2" / sub).mkdir(parents=True)
    (tmp_path / "kitti2" / "label_2" / "000001.txt").write_text(label)
    no_p2 = "\n".join(line for line in calib.splitlines() if not line.startswith("P2"))
    (tmp_path / "kitti2" / "calib" / "000001.txt").write_text(no_p2)
    with pytest.raises(LabelError, match="lacks R0_rect, Tr_velo_to_cam or P2"):
        read_labels(tmp_path / "kitti2", names_of(src))


def test_some_labels_match_no_frame(tmp_path: Path, caplog):
    src = box_scene(tmp_path)
    lab = tmp_path / "lab"
    lab.mkdir()
    for name in ("000000", "000002", "000009"):
        (lab / f"{name}.txt").write_text("5 1 0 0.6 0.6 1.7 0 Pedestrian\n")
    labels = read_labels(lab, names_of(src))
    assert sorted(labels.frames) == [0, 2] and labels.unmatched == ["000009.txt"]
    assert "1 label entries match no frame" in caplog.text
