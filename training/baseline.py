"""The baseline the CNN is measured against: an RBF-SVM on the classic hand-built cluster features of Kidono
et al. (2011), the set Yan's and Koide's detectors use, trained and tested on the same splits.

    python -m training.baseline --config configs/train/default.yaml

Features (61): number of points, minimum range, the 3D covariance (6), the normalised moment of inertia tensor
(6), a slice feature (the cluster cut into 10 height slices, each slice's extent along the cluster's two main
horizontal axes: 20), and the reflection intensity (mean, standard deviation, 25-bin histogram: 27).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from training.config import load
from training.dataset import ClusterSet
from training.train import metrics, split_by_group

N_SLICES, N_BINS = 10, 25


def kidono_features(data: ClusterSet) -> np.ndarray:
    """(n, 61) features of every cluster."""
    n = len(data)
    lab = data.labels()
    p = data.points.astype(np.float64)
    cnt = np.bincount(lab, minlength=n).astype(np.float64)
    starts = data.offsets[:-1]
    f_n = cnt
    f_min = np.minimum.reduceat(np.linalg.norm(p, axis=1), starts)
    mean = np.stack([np.bincount(lab, p[:, a], n) for a in range(3)], 1) / cnt[:, None]
    d = p - mean[lab]
    pairs = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
    cov = np.stack([np.bincount(lab, d[:, a] * d[:, b], n) for a, b in pairs], 1) / cnt[:, None]
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    inertia = (
        np.stack(
            [np.bincount(lab, v, n) for v in (y * y + z * z, -x * y, -x * z, x * x + z * z, -y * z, x * x + y * y)], 1
        )
        / cnt[:, None]
    )
    # slices: extents along the main horizontal axes, per tenth of the cluster's height
    sxx, syy, sxy = cov[:, 0], cov[:, 3], cov[:, 1]
    yaw = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    c, s = np.cos(yaw)[lab], np.sin(yaw)[lab]
    u, v = c * x + s * y, -s * x + c * y
    zmin, zmax = np.minimum.reduceat(p[:, 2], starts), np.maximum.reduceat(p[:, 2], starts)
    sl = np.clip(
        ((p[:, 2] - zmin[lab]) / np.maximum(zmax - zmin, 1e-6)[lab] * N_SLICES).astype(np.int64), 0, N_SLICES - 1
    )
    key = lab * N_SLICES + sl
    order = np.argsort(key, kind="stable")
    k_sorted = key[order]
    present, first = np.unique(k_sorted, return_index=True)
    slices = np.zeros((n * N_SLICES, 2))
    for j, vals in enumerate((u, v)):
        vs = vals[order]
        slices[present, j] = np.maximum.reduceat(vs, first) - np.minimum.reduceat(vs, first)
    slices = slices.reshape(n, 2 * N_SLICES)
    # reflection intensity
    inten = data.intensity.astype(np.float64)
    i_mean = np.bincount(lab, inten, n) / cnt
    i_std = np.sqrt(np.maximum(np.bincount(lab, inten**2, n) / cnt - i_mean**2, 0))
    b = np.clip((inten / 100.0 * N_BINS).astype(np.int64), 0, N_BINS - 1)
    hist = np.bincount(lab * N_BINS + b, 1.0 / cnt[lab], n * N_BINS).reshape(n, N_BINS)
    return np.hstack([f_n[:, None], f_min[:, None], cov, inertia, slices, i_mean[:, None], i_std[:, None], hist])


def train_svm(data: ClusterSet, split, max_train: int = 20000, seed: int = 0):
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    feats = kidono_features(data)
    rng = np.random.default_rng(seed)
    train = split.train if len(split.train) <= max_train else rng.choice(split.train, max_train, replace=False)
    model = make_pipeline(StandardScaler(), SVC(kernel="rbf", C=10.0, gamma="scale", class_weight="balanced"))
    t0 = time.perf_counter()
    model.fit(feats[train], data.y[train])
    fit_s = time.perf_counter() - t0
    test = split.test
    t0 = time.perf_counter()
    pred = model.predict(feats[test])
    us = (time.perf_counter() - t0) / max(len(test), 1) * 1e6
    out = metrics(data.y[test], pred, data.range_m[test])
    out.update(fit_seconds=round(fit_s, 1), us_per_cluster=us, trained_on=int(len(train)))
    return model, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=Path("configs/train/default.yaml"))
    ap.add_argument("--out", type=Path, default=Path("training/results/baseline.json"))
    args = ap.parse_args()
    cfg = load(args.config)
    data = ClusterSet.load(Path(cfg.dataset.out))
    split = split_by_group(data, cfg.train.test_fraction, cfg.train.val_fraction, cfg.train.seed)
    _, report = train_svm(data, split, seed=cfg.train.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(
        f"SVM baseline: accuracy {report['accuracy']:.4f}, precision {report['precision']:.4f}, recall "
        f"{report['recall']:.4f}, F1 {report['f1']:.4f} on {report['n']} test clusters"
    )


if __name__ == "__main__":
    main()
