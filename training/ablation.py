"""The paper's ablations on lopf's data: `python -m training.ablation --config configs/train/default.yaml`.

Table III: f5 grids 8×8×16, 8×8×8, 8×8×4, 4×4×8, 4×4×4 (accuracy, µs per cluster, convergence epoch).
Table IV: f1-f4 only (the dense branch), f5 only (the U-shaped branch), all five. Every run trains on the same
subset of the cluster dataset with the same splits, seed and epoch cap; the tables, with the paper's numbers
beside ours, are written to training/ablation.md.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from training.config import load
from training.dataset import ClusterSet
from training.train import train

PAPER_III = {
    (8, 8, 16): (0.887, 151, 414),
    (8, 8, 8): (0.930, 93, 804),
    (8, 8, 4): (0.9275, 71, 628),
    (4, 4, 8): (0.925, 51, 623),
    (4, 4, 4): (0.9125, 41, 707),
}
PAPER_IV = {"f1-f4": 0.855, "f5": 0.8825, "f1-f5": 0.9275}


def subset_groups(data: ClusterSet, max_clusters: int, seed: int) -> ClusterSet:
    """Whole recordings, at random, until about max_clusters clusters."""
    rng = np.random.default_rng(seed)
    groups = rng.permutation(np.unique(data.group))
    sizes = np.array([(data.group == g).sum() for g in groups])
    keep = groups[np.cumsum(sizes) <= max_clusters]
    return data.subset(np.isin(data.group, keep))


def run(data: ClusterSet, base, grid, use_2d=True, use_3d=True, log=print) -> dict:
    cfg = base.model_copy(update={"grid": grid, "use_2d": use_2d, "use_3d": use_3d})
    _, report = train(data, cfg, log=lambda *_: None)
    log(
        f"  grid {grid} 2d={use_2d} 3d={use_3d}: accuracy {report['accuracy']:.4f}, "
        f"{report['us_per_cluster']:.0f} µs/cluster, {report['epochs']} epochs"
    )
    return {k: v for k, v in report.items() if k != "history"}


def markdown(iii: dict, iv: dict, n: int, epochs: int) -> str:
    lines = [
        "# Ablations (paper Tables III and IV) on lopf's simulated cluster data",
        "",
        f"Each network trained on the same {n} clusters (whole recordings; recordings held out for the test), "
        f"Adam lr 1e-3 β (0.9, 0.99), at most {epochs} epochs with early stopping. µs per cluster: lopf's "
        "numpy inference, batches of 32, one core of this machine. Convergence epoch: the paper's, the first "
        "epoch with training accuracy ≥ 99.9% (— when not reached); best epoch: lowest validation loss.",
        "",
        f"The held-out test of this subset has {next(iter(iii.values()))['n'] if iii else '?'} clusters: accuracies "
        "within about ±1.5 points of each other are not told apart by it. The timings were taken while other "
        "jobs shared the machine's two cores; `lopf bench` has the detector's timings on a quiet core.",
        "",
        "## Table III: the size of f5",
        "",
        "| f5 grid | accuracy (ours) | accuracy (paper) | µs per cluster (ours) | µs (paper) | convergence "
        "epoch (ours) | (paper) | best epoch (ours) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for grid, (pa, pt, pc) in PAPER_III.items():
        r = iii.get(grid)
        if r is None:
            lines.append(f"| {'×'.join(map(str, grid))} | not run yet | {pa:.4f} | | {pt} | | {pc} | |")
            continue
        conv = r["convergence_epoch"] or "—"
        lines.append(
            f"| {'×'.join(map(str, grid))} | {r['accuracy']:.4f} | {pa:.4f} | {r['us_per_cluster']:.0f} | "
            f"{pt} | {conv} | {pc} | {r['best_epoch']} |"
        )
    lines += [
        "",
        "## Table IV: the features",
        "",
        "| features | accuracy (ours) | accuracy (paper) | precision | recall |",
        "|---|---|---|---|---|",
    ]
    for name, pa in PAPER_IV.items():
        r = iv.get(name)
        if r is None:
            lines.append(f"| {name} | not run yet | {pa:.4f} | | |")
            continue
        lines.append(
            f"| {name} | {r['accuracy']:.4f} | {PAPER_IV[name]:.4f} | {r['precision']:.4f} | {r['recall']:.4f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=Path("configs/train/default.yaml"))
    ap.add_argument("--clusters", type=int, default=20000, help="clusters in the ablation's subset")
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--out", type=Path, default=Path("training/ablation.md"))
    ap.add_argument("--fresh", action="store_true", help="ignore the results of an earlier, interrupted run")
    ap.add_argument("--report-only", action="store_true", help="write the tables from the runs finished so far")
    args = ap.parse_args()
    cfg = load(args.config)
    data = subset_groups(ClusterSet.load(Path(cfg.dataset.out)), args.clusters, cfg.train.seed)
    base = cfg.train.model_copy(update={"epochs": args.epochs, "patience": 6})
    print(f"ablation on {len(data)} clusters")
    # each finished run is kept in the JSON at once, so an interrupted ablation resumes where it stopped
    store = args.out.with_suffix(".json")
    done = json.loads(store.read_text()) if store.exists() and not args.fresh else {}
    done = {k: v for k, v in done.items() if k.startswith(("iii:", "iv:"))}

    def cached(key: str, *a, **kw) -> dict:
        if key not in done:
            done[key] = run(data, base, *a, **kw)
            store.write_text(json.dumps(done, indent=2) + "\n")
        return done[key]

    if args.report_only:
        iii = {g: done[k] for g in PAPER_III if (k := "iii:" + "×".join(map(str, g))) in done}
        iv = {n: done[k] for n in ("f1-f4", "f5") if (k := "iv:" + n) in done}
        if (8, 8, 4) in iii:
            iv["f1-f5"] = iii[(8, 8, 4)]
        args.out.write_text(markdown(iii, iv, len(data), args.epochs))
        print(f"wrote {args.out} from {len(done)} finished runs")
        return
    iii = {grid: cached("iii:" + "×".join(map(str, grid)), grid) for grid in PAPER_III}
    iv = {
        "f1-f4": cached("iv:f1-f4", (8, 8, 4), use_3d=False),
        "f5": cached("iv:f5", (8, 8, 4), use_2d=False),
        "f1-f5": iii[(8, 8, 4)],
    }
    args.out.write_text(markdown(iii, iv, len(data), args.epochs))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
