"""The training pipeline end to end on a small simulated set, the SVM baseline, and the dataset's labelling on
real frames (boxes only) and simulated ones (instances), and the thinning of denser sensors to 16 beams."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import shared
from lopf.config import LopfConfig, load_config
from lopf.detection.classifier import Classifier
from lopf.detection.detector import Detector
from lopf.detection.features import FeatureSpec
from lopf.io import open_source
from lopf.io.labels import read_labels
from lopf.sim.simulator import Simulation
from lopf.sim.suite import make_scenario
from training.baseline import kidono_features, train_svm
from training.build import build
from training.config import TrainingConfig
from training.dataset import VLP16_BEAMS, Augmenter, ClusterSet, decimate_to_vlp16, farther_view, frame_clusters
from training.train import split_by_group, train


@pytest.fixture(scope="module")
def small_set(tmp_path_factory) -> ClusterSet:
    cfg = TrainingConfig.model_validate(
        {
            "dataset": {
                "scenarios": ["cluttered-3", "side-by-side", "crowd"],
                "seeds": [0, 1],
                "frames": 4,
                "every": 25,
                "workers": 2,
            }
        }
    )
    data = build(cfg.dataset, log=lambda *_: None)
    path = tmp_path_factory.mktemp("d") / "clusters.npz"
    data.save(path)
    return ClusterSet.load(path)


def test_dataset_holds_labelled_clusters(small_set: ClusterSet):
    assert len(small_set) > 200 and 0.05 < small_set.y.mean() < 0.8
    assert set(small_set.kind[small_set.y == 1]) == {"person"}
    assert small_set.augmented.mean() == pytest.approx(0.5, abs=0.01)  # one copy of each
    x2d, f5 = small_set.features(FeatureSpec())
    assert x2d.shape == (len(small_set), 145) and f5.shape == (len(small_set), 8, 8, 4)
    assert np.allclose(f5.reshape(len(f5), -1).sum(axis=1), 1.0, atol=1e-4)


def test_splits_keep_recordings_apart(small_set: ClusterSet):
    s = split_by_group(small_set, 0.2, 0.2, 0)
    groups = [set(small_set.group[i]) for i in (s.train, s.val, s.test)]
    assert not (groups[0] & groups[1]) and not (groups[0] & groups[2]) and not (groups[1] & groups[2])
    assert not small_set.augmented[s.test].any() and not small_set.augmented[s.val].any()


def test_train_writes_a_checkpoint_lopf_loads(small_set: ClusterSet, tmp_path: Path):
    cfg = TrainingConfig.model_validate(
        {"train": {"epochs": 2, "patience": 2, "test_fraction": 0.2, "val_fraction": 0.2}}
    ).train
    clf, report = train(small_set, cfg, log=lambda *_: None)
    assert report["epochs"] == 2 and {"accuracy", "precision", "recall", "f1", "confusion", "by_range"} <= set(report)
    path = tmp_path / "det.pt"
    clf.save(path, {"note": "test"})
    loaded = Classifier.load(path)
    assert loaded.meta == {"note": "test"} and loaded.norm == clf.norm
    frame, _ = Simulation(make_scenario("crossing", seed=9, frames=1)).frame(0)
    out = Detector.from_config(LopfConfig(), classifier=loaded).detect(frame.points)
    assert len(out.clusters) > 0 and np.all((out.clusters.score >= 0) & (out.clusters.score <= 1))


def test_svm_baseline_on_the_same_splits(small_set: ClusterSet):
    f = kidono_features(small_set)
    assert f.shape == (len(small_set), 61) and np.isfinite(f).all()
    _, report = train_svm(small_set, split_by_group(small_set, 0.2, 0.2, 0))
    assert report["accuracy"] > 0.6 and report["n"] > 0


def test_dataset_keeps_each_points_beam(small_set: ClusterSet):
    assert small_set.ring.shape == (len(small_set.points),)
    assert small_set.ring.min() >= 0 and small_set.ring.max() <= 63  # simulated frames all carry rings


def test_a_cluster_moved_farther_keeps_the_beams_that_would_reach_it():
    """A VLP-16 person at 3-5 m moved twice as far: about half its rings (those whose elevation is twice
    tan(beam)) and a quarter of its points; without rings, one point in f at random."""
    frame, _ = Simulation(make_scenario("crossing", seed=3, frames=60)).frame(50)
    detector = Detector.from_config(LopfConfig(), front_end_only=True)
    cs = frame_clusters(detector, frame.points, "instances", group=0)
    rng = np.random.default_rng(0)
    people = np.flatnonzero((cs.y == 1) & (cs.range_m > 3) & (cs.range_m < 5))
    assert len(people) >= 2
    for i in people:
        a, b = cs.offsets[i], cs.offsets[i + 1]
        xyz, ring = cs.points[a:b].astype(np.float64), cs.ring[a:b]
        keep = farther_view(xyz, ring, 2.0, rng)
        n_rings, kept_rings = len(np.unique(ring)), len(np.unique(ring[keep]))
        assert abs(kept_rings - n_rings / 2) <= 1.5
        assert 0.12 < keep.sum() / len(xyz) < 0.4
        slope = xyz[keep, 2] / np.hypot(xyz[keep, 0], xyz[keep, 1])
        beam = np.tan(np.radians(VLP16_BEAMS)) * 2.0
        assert np.all(np.abs(slope[:, None] - beam[None, :]).min(axis=1) < np.tan(np.radians(2.0)))
        no_rings = farther_view(xyz, np.full(len(xyz), -1, np.int16), 2.0, rng)
        assert 0.35 < no_rings.mean() < 0.65
    q, v, g = Augmenter(rng)(cs.points[a:b], cs.intensity[a:b], cs.ring[a:b])
    assert len(q) == len(v) == len(g) >= 5


def test_a_small_piece_of_a_person_can_be_labelled_not_a_person():
    """A person's points may fall into two clusters: with dataset.piece_ratio, one holding under that share of
    the person's largest cluster (15 points beside 227) is a "person piece", not a person; half a person split
    off the other half (603 points beside 1,316, as dp-means cuts it without dpmeans_merge_m) stays one; by
    default every cluster of a person is one. (Both are pieces that clustering.join_m, when set, joins to their
    bodies.)"""
    detector = Detector.from_config(LopfConfig(), front_end_only=True)  # join_m 0: pieces apart
    frame, _ = Simulation(make_scenario("crossing", seed=3, frames=60)).frame(40)
    joined = Detector.from_config(load_config(None, {"clustering": {"join_m": 0.38}}), front_end_only=True)
    assert "person piece" not in frame_clusters(joined, frame.points, "instances", group=0, piece_ratio=0.25).kind
    every = frame_clusters(detector, frame.points, "instances", group=0)
    main = frame_clusters(detector, frame.points, "instances", group=0, piece_ratio=0.25)
    piece = np.flatnonzero(main.kind == "person piece")
    assert len(piece) == 1 and every.y[piece[0]] == 1 and main.y[piece[0]] == 0
    assert main.y.sum() == every.y.sum() - 1 and "person piece" not in every.kind
    n = np.diff(main.offsets)
    assert n[piece[0]] < 0.25 * n[main.y == 1].min()
    frame, _ = Simulation(make_scenario("side-by-side", seed=1, frames=1)).frame(0)
    cutting = Detector.from_config(load_config(None, {"clustering": {"dpmeans_merge_m": 0}}), front_end_only=True)
    halves = frame_clusters(cutting, frame.points, "instances", group=0, piece_ratio=0.25)  # one person in halves
    assert halves.y.sum() == frame_clusters(cutting, frame.points, "instances", group=0).y.sum() == 3
    assert frame_clusters(detector, frame.points, "instances", group=0).y.sum() == 2  # merged, they are one


def test_denser_sensors_thin_to_sixteen_beams():
    frame, _ = Simulation(make_scenario("campus-follow", seed=2, frames=1, sensor="hdl64e")).frame(0)
    thin = decimate_to_vlp16(frame.points)
    elev = np.degrees(np.arctan2(thin["z"], np.hypot(thin["x"], thin["y"])))
    assert len(np.unique(thin["ring"])) <= 16 and len(thin) < len(frame) / 3
    for r in np.unique(thin["ring"]):
        assert abs(np.median(elev[thin["ring"] == r]) - VLP16_BEAMS[r]) < 0.6


def test_real_frames_are_labelled_by_their_boxes():
    """KITTI (HDL-64E, no ring field) thinned to 16 beams: the pedestrian becomes a person cluster."""
    root = shared("kitti-object-openpcdet-pr653/training")
    src = open_source(root / "velodyne")
    labels = read_labels(root, [p.name for p in src.files])
    frame = next(iter(src))
    thin = decimate_to_vlp16(frame.points)
    assert "ring" in thin.dtype.names and thin["ring"].max() <= 15
    detector = Detector.from_config(LopfConfig(), front_end_only=True)
    cs = frame_clusters(
        detector, thin, labels.get(0).objects, group=0, augmenter=Augmenter(np.random.default_rng(0)), copies=1
    )
    people = (cs.y == 1) & ~cs.augmented
    assert people.sum() >= 1 and np.all(cs.range_m[people] == pytest.approx(8.9, abs=1.0))
    assert ((cs.y == 1) & cs.augmented).sum() == people.sum()  # their augmented copies are labelled too
    # what the camera does not see is unlabelled, not empty of people: no negatives from there
    lf = labels.get(0)
    seen = frame_clusters(detector, thin, lf.objects, group=0, in_view=lf.in_view)

    def centres(c: ClusterSet, which) -> np.ndarray:
        return np.array([c.points[c.offsets[i] : c.offsets[i + 1]].mean(axis=0) for i in np.flatnonzero(which)])

    assert 0 < len(seen) < (~cs.augmented).sum() and (seen.y == 1).sum() == people.sum()
    assert lf.in_view(centres(seen, np.ones(len(seen), bool))).all()
    assert not lf.in_view(centres(cs, ~cs.augmented)).all()


def test_training_config_is_strict(tmp_path: Path):
    from lopf.errors import ConfigError
    from training.config import load

    path = tmp_path / "t.yaml"
    path.write_text(yaml.safe_dump({"train": {"epoch": 3}}))
    with pytest.raises(ConfigError, match="epoch"):
        load(path)


def test_the_dataset_is_cut_by_the_detector_settings_it_names(tmp_path: Path):
    """`dataset.lopf` sets the front end that cuts the clusters, so a network is trained on what it will see."""
    from training.config import load

    base = {"scenarios": ["side-by-side"], "seeds": [0], "frames": 1, "copies": 0, "workers": 1}
    default = build(TrainingConfig.model_validate({"dataset": base}).dataset, log=lambda *_: None)
    path = tmp_path / "t.yaml"
    path.write_text(yaml.safe_dump({"dataset": {**base, "lopf": {"clustering": {"max_points": 150}}}}))
    small = build(load(path).dataset, log=lambda *_: None)
    assert np.diff(default.offsets).max() > 150 >= np.diff(small.offsets).max()
    assert 0 < len(small) < len(default)

    path.write_text(yaml.safe_dump({"dataset": {"lopf": {"clustering": {"max_pionts": 150}}}}))
    from lopf.errors import ConfigError

    with pytest.raises(ConfigError, match=r"dataset\.lopf: unknown key 'clustering\.max_pionts'"):
        load(path)
