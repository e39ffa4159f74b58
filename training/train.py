"""Train lopf's person classifier: `python -m training.train --config configs/train/default.yaml`.

The paper's settings (Adam, lr 1e-3, β (0.9, 0.99), ε 1e-8, up to 1000 epochs, 90/10 split), with early
stopping on a validation split, recordings kept apart between the splits, the loss weighted by class
frequency. Writes a checkpoint that carries its hyper-parameters and feature normalisation, and a report of
the held-out test: accuracy, precision, recall, F1, confusion matrix, accuracy by range.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lopf.detection.features import FeatureSpec
from training.config import TrainConfig, load
from training.dataset import Augmenter, ClusterSet, cloud_features

RANGE_BANDS = ((0, 5), (5, 10), (10, 15), (15, 25))


@dataclass
class Split:
    train: np.ndarray
    val: np.ndarray
    test: np.ndarray


def split_by_group(data: ClusterSet, test_fraction: float, val_fraction: float, seed: int) -> Split:
    """Whole recordings go to one split; validation and test hold original (not augmented) clusters only."""
    rng = np.random.default_rng(seed)
    groups = np.unique(data.group)
    rng.shuffle(groups)
    n_test = max(1, int(round(len(groups) * test_fraction)))
    n_val = max(1, int(round(len(groups) * val_fraction)))
    test_g, val_g = groups[:n_test], groups[n_test : n_test + n_val]
    in_test, in_val = np.isin(data.group, test_g), np.isin(data.group, val_g)
    original = ~data.augmented
    return Split(
        train=np.flatnonzero(~in_test & ~in_val),
        val=np.flatnonzero(in_val & original),
        test=np.flatnonzero(in_test & original),
    )


def normalisation(x2d: np.ndarray) -> dict:
    return {
        "f1_mean": float(x2d[:, 0].mean()),
        "f1_std": float(x2d[:, 0].std() + 1e-6),
        "f2_mean": float(x2d[:, 1].mean()),
        "f2_std": float(x2d[:, 1].std() + 1e-6),
    }


def standardise(x2d: np.ndarray, norm: dict) -> np.ndarray:
    out = x2d.copy()
    out[:, 0] = (out[:, 0] - norm["f1_mean"]) / norm["f1_std"]
    out[:, 1] = (out[:, 1] - norm["f2_mean"]) / norm["f2_std"]
    return out


def metrics(y: np.ndarray, pred: np.ndarray, range_m: np.ndarray | None = None) -> dict:
    tp, tn = int(((pred == 1) & (y == 1)).sum()), int(((pred == 0) & (y == 0)).sum())
    fp, fn = int(((pred == 1) & (y == 0)).sum()), int(((pred == 0) & (y == 1)).sum())
    precision = tp / max(tp + fp, 1)
    recall = tp / max(tp + fn, 1)
    out = {
        "n": int(len(y)),
        "accuracy": (tp + tn) / max(len(y), 1),
        "precision": precision,
        "recall": recall,
        "f1": 2 * precision * recall / max(precision + recall, 1e-9),
        "confusion": {"tp": tp, "fp": fp, "fn": fn, "tn": tn},
    }
    if range_m is not None:
        out["by_range"] = {}
        for lo, hi in RANGE_BANDS:
            m = (range_m >= lo) & (range_m < hi)
            if m.any():
                out["by_range"][f"{lo}-{hi} m"] = {
                    "n": int(m.sum()),
                    "accuracy": float((pred[m] == y[m]).mean()),
                    "recall": float(pred[m & (y == 1)].mean()) if (m & (y == 1)).any() else None,
                }
    return out


def train(data: ClusterSet, cfg: TrainConfig, log=print) -> tuple:
    """(Classifier, report dict). The network trains in torch; evaluation uses lopf's own inference."""
    import torch

    from lopf.detection.classifier import Classifier
    from lopf.detection.model import LoPFNet

    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    spec = FeatureSpec(grid=tuple(cfg.grid))
    t0 = time.perf_counter()
    x2d, f5 = data.features(spec)
    log(f"features of {len(data)} clusters in {time.perf_counter() - t0:.0f} s")
    split = split_by_group(data, cfg.test_fraction, cfg.val_fraction, cfg.seed)
    norm = normalisation(x2d[split.train])
    x2d_std = standardise(x2d, norm)
    y = data.y.astype(np.int64)
    cls = 1 - y  # the network's classes in the paper's softmax order: 0 person, 1 not person
    net = LoPFNet(grid=spec.grid, n_2d=spec.n_2d, use_2d=cfg.use_2d, use_3d=cfg.use_3d)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, betas=tuple(cfg.betas), eps=cfg.eps)
    counts = np.bincount(cls[split.train], minlength=2).astype(np.float64)
    weight = torch.tensor(counts.sum() / (2 * np.maximum(counts, 1)), dtype=torch.float32)

    def tensors(idx):
        return (torch.from_numpy(x2d_std[idx]), torch.from_numpy(f5[idx][:, None]), torch.from_numpy(cls[idx]))

    xv2, xv3, yv = tensors(split.val)
    rng = np.random.default_rng(cfg.seed)
    augmenter = Augmenter(np.random.default_rng([cfg.seed, 1]))
    best, best_loss, stale, history, converged = None, np.inf, 0, [], None
    for epoch in range(1, cfg.epochs + 1):
        net.train()
        order = rng.permutation(split.train)
        e2, e3 = x2d_std[order], f5[order]
        fresh = np.flatnonzero(rng.random(len(order)) < cfg.augment)
        if len(fresh):  # this epoch's augmented copies in place of some clusters
            a2, e3[fresh] = augmented_features(data, order[fresh], augmenter, spec)
            e2[fresh] = standardise(a2, norm)
        ye = cls[order]
        correct = 0
        for i in range(0, len(order), cfg.batch):
            sl = slice(i, i + cfg.batch)
            b2, b3, by = torch.from_numpy(e2[sl]), torch.from_numpy(e3[sl][:, None]), torch.from_numpy(ye[sl])
            opt.zero_grad()
            logits = net(b2, b3)
            loss = torch.nn.functional.cross_entropy(logits, by, weight=weight)
            loss.backward()
            opt.step()
            correct += int((logits.argmax(1) == by).sum())
        net.eval()
        with torch.no_grad():
            lv = net(xv2, xv3)
            val_loss = float(torch.nn.functional.cross_entropy(lv, yv, weight=weight))
            val_acc = float((lv.argmax(1) == yv).float().mean())
        train_acc = correct / len(order)
        if converged is None and train_acc >= 0.999:
            converged = epoch
        history.append({"epoch": epoch, "train_acc": train_acc, "val_loss": val_loss, "val_acc": val_acc})
        log(f"epoch {epoch}: train acc {train_acc:.4f}, val loss {val_loss:.4f}, val acc {val_acc:.4f}")
        if val_loss < best_loss - 1e-4:
            best_loss, stale = val_loss, 0
            best = {k: v.clone() for k, v in net.state_dict().items()}
        else:
            stale += 1
            if stale >= cfg.patience:
                break
    net.load_state_dict(best)
    clf = Classifier(net, spec, norm)
    report = evaluate(clf, x2d, f5, data, split.test)
    report.update(
        epochs=len(history),
        best_epoch=int(np.argmin([h["val_loss"] for h in history])) + 1,
        convergence_epoch=converged,
        train_seconds=round(time.perf_counter() - t0, 1),
        sizes={"train": len(split.train), "val": len(split.val), "test": len(split.test)},
        people_share=float(y[split.train].mean()),
        history=history,
    )
    return clf, report


def augmented_features(data: ClusterSet, idx: np.ndarray, augmenter: Augmenter, spec: FeatureSpec) -> tuple:
    """(x2d with f1, f2 raw, f5) of a fresh augmented copy of each of the clusters `idx`."""
    o = data.offsets
    clouds = [
        augmenter(data.points[o[i] : o[i + 1]], data.intensity[o[i] : o[i + 1]], data.ring[o[i] : o[i + 1]])[0]
        for i in idx
    ]
    return cloud_features(np.concatenate(clouds), np.array([len(c) for c in clouds]), spec)


def evaluate(clf, x2d: np.ndarray, f5: np.ndarray, data: ClusterSet, idx: np.ndarray) -> dict:
    """Test metrics of a classifier on clusters `idx`, and its inference time per cluster in batches of 32."""
    from lopf.detection.classifier import standardized_inputs
    from lopf.detection.features import Features

    k = clf.spec
    f = Features(
        x2d[idx, 0],
        x2d[idx, 1],
        x2d[idx, 2 : 2 + k.f3_bins[0] * k.f3_bins[1]].reshape(-1, *k.f3_bins),
        x2d[idx, 2 + k.f3_bins[0] * k.f3_bins[1] :].reshape(-1, *k.f4_bins),
        f5[idx],
    )
    prob = clf.person_probability(f)
    pred = (prob > clf.threshold).astype(np.int64)
    out = metrics(data.y[idx], pred, data.range_m[idx])
    a, b = standardized_inputs(f, clf.norm)
    times = []
    for i in range(0, min(len(idx), 32 * 30), 32):
        t0 = time.perf_counter()
        clf.fast.logits(a[i : i + 32], b[i : i + 32])
        times.append((time.perf_counter() - t0) / len(a[i : i + 32]))
    out["us_per_cluster"] = float(np.median(times) * 1e6) if times else None
    return out


def report_markdown(report: dict, title: str) -> str:
    c = report["confusion"]
    lines = [
        f"# {title}",
        "",
        f"Held-out test: {report['n']} clusters from recordings not trained on "
        f"({report['sizes']['train']} training, {report['sizes']['val']} validation clusters).",
        "",
        "| accuracy | precision | recall | F1 | µs per cluster (batches of 32) | epochs (best) |",
        "|---|---|---|---|---|---|",
        f"| {report['accuracy']:.4f} | {report['precision']:.4f} | {report['recall']:.4f} | {report['f1']:.4f} "
        f"| {report['us_per_cluster']:.0f} | {report['epochs']} ({report['best_epoch']}) |",
        "",
        "Confusion (rows: truth): | person | not person |",
        "|---|---|---|",
        f"| person | {c['tp']} | {c['fn']} |",
        f"| not person | {c['fp']} | {c['tn']} |",
        "",
        "| range | clusters | accuracy | person recall |",
        "|---|---|---|---|",
    ]
    for band, r in report.get("by_range", {}).items():
        rec = "" if r["recall"] is None else f"{r['recall']:.4f}"
        lines.append(f"| {band} | {r['n']} | {r['accuracy']:.4f} | {rec} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=Path("configs/train/default.yaml"))
    ap.add_argument("--data", type=Path, default=None, help="cluster dataset (default: the config's; built if missing)")
    ap.add_argument("--out", type=Path, default=None, help="checkpoint to write (default: the config's)")
    args = ap.parse_args()
    cfg = load(args.config)
    data_path = args.data or Path(cfg.dataset.out)
    if not data_path.exists():
        from training.build import build

        print(f"{data_path} missing: building it")
        build(cfg.dataset).save(data_path)
    data = ClusterSet.load(data_path)
    clf, report = train(data, cfg.train)
    out = args.out or Path(cfg.train.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "dataset": str(data_path),
        "clusters": len(data),
        "people": int(data.y.sum()),
        "jobs": len(data.meta.get("jobs", [])),
        "test": {k: v for k, v in report.items() if k != "history"},
        "config": cfg.model_dump(mode="json"),
    }
    clf.save(out, meta)
    Path(cfg.train.report).parent.mkdir(parents=True, exist_ok=True)
    Path(cfg.train.report).write_text(report_markdown(report, "lopf person classifier: training report"))
    Path(cfg.train.report).with_suffix(".json").write_text(json.dumps(report, indent=2) + "\n")
    print(
        f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB); test accuracy {report['accuracy']:.4f}, precision "
        f"{report['precision']:.4f}, recall {report['recall']:.4f}"
    )


if __name__ == "__main__":
    main()
