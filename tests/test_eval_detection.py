"""Detection metrics against label boxes: hand-made cases with known answers."""

import numpy as np
import pytest

from lopf.detection.clustering import Boxes, cluster_boxes
from lopf.detection.detector import Clusters
from lopf.detection.features import compute_features
from lopf.eval.detection import DetectionMetrics, boxes_overlap
from lopf.io.labels import LabelBox, LabelFrame

RNG = np.random.default_rng(4)


def blob(center, n=200, size=(0.4, 0.4, 1.6)):
    return np.asarray(center) + (RNG.random((n, 3)) - 0.5) * np.asarray(size)


def clusters_of(parts, is_person):
    xyz = np.vstack(parts)
    labels = np.concatenate([np.full(len(p), k) for k, p in enumerate(parts)])
    k = len(parts)
    boxes = cluster_boxes(xyz, labels, k)
    feats = compute_features(xyz, labels, k)
    centroid = np.stack([p.mean(axis=0) for p in parts])
    return xyz, Clusters(
        labels,
        boxes,
        centroid,
        np.array([len(p) for p in parts]),
        feats,
        np.where(is_person, 0.9, 0.1),
        np.asarray(is_person),
    )


def test_metrics_of_a_frame_with_known_answers():
    person_a, person_b = blob((3, 0, 0)), blob((12, 2, 0))  # one found, one missed
    pole, table = blob((5, -2, 0), 80, (0.2, 0.2, 2.0)), blob((7, 1, -0.4), 300, (1.0, 0.6, 0.8))
    xyz, cl = clusters_of([person_a, person_b, pole, table], [True, False, True, False])
    label = LabelFrame(
        frame=0,
        objects=[
            LabelBox(np.array([3.0, 0, 0]), np.array([0.6, 0.6, 1.8]), 0.0, "person"),
            LabelBox(np.array([12.0, 2, 0]), np.array([0.6, 0.6, 1.8]), 0.0, "person"),
            LabelBox(np.array([20.0, 0, 0]), np.array([0.6, 0.6, 1.8]), 0.0, "person"),  # no points: not counted
        ],
    )
    m = DetectionMetrics()
    m.add(xyz, cl, label)
    s = m.summary()
    assert s["ACC"] == pytest.approx(2 / 4)  # person_a and the table right; person_b and the pole wrong
    assert s["PPV"] == pytest.approx(1 / 2)  # two detections, one a person
    assert s["recall"] == pytest.approx(1 / 2)  # two people with points, one found
    assert s["P_LCAS"] == pytest.approx(1 / 2)
    assert s["e_m"] < 0.1
    assert s["by_range"]["0-5 m"]["recall"] == 1.0 and s["by_range"]["10-15 m"]["recall"] == 0.0
    assert s["candidate_clusters_per_frame"] == 4 and s["people_detected_per_frame"] == 2


def test_unlabelled_frames_do_not_count():
    xyz, cl = clusters_of([blob((3, 0, 0))], [True])
    m = DetectionMetrics()
    m.add(xyz, cl, None)
    assert m.summary()["frames"] == 0 and m.summary()["PPV"] is None


def test_box_overlap():
    a = (np.zeros(3), np.array([1.0, 1.0, 1.0]), 0.0)
    assert boxes_overlap(*a, np.array([0.9, 0, 0]), np.ones(3), 0.0)
    assert not boxes_overlap(*a, np.array([1.1, 0, 0]), np.ones(3), 0.0)
    assert boxes_overlap(*a, np.array([1.1, 0, 0]), np.ones(3), np.pi / 4)  # turned, its corner reaches in
    assert not boxes_overlap(*a, np.array([0, 0, 1.5]), np.ones(3), 0.0)
    assert isinstance(Boxes(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)), Boxes)


def test_the_evaluation_script_reports_a_config_it_cannot_use(tmp_path):
    """`scripts/eval_detection.py --config FILE` evaluates the detector of that config; a file it cannot read or a
    setting lopf does not know is one clear message, not a traceback."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "eval_detection.py"
    bad = tmp_path / "bad.yaml"
    bad.write_text("clustering:\n  retry_factr: 0.6\n")
    for path, what in ((tmp_path / "none.yaml", "cannot read config"), (bad, "unknown key 'clustering.retry_factr'")):
        proc = subprocess.run(
            [sys.executable, str(script), "--config", str(path), "--seeds", "100", "--frames", "1"],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert proc.returncode != 0 and what in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
