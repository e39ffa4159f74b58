"""The UKF against the particle filter by the number of particles (as the particle-filter paper's Table 2):
tracking accuracy and the tracker's ms per frame on simulated scenarios, with the simulator's poses.

    python scripts/pf_vs_ukf.py [--seeds 1000,1001] [--scenarios crossing,side-by-side,crowd] [--out FILE.md]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from lopf.config import load_config
from lopf.eval.suite import run_one


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="1000,1001")
    ap.add_argument("--scenarios", default="crossing,side-by-side,crowd")
    ap.add_argument("--particles", default="50,100,300,1000")
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    scenarios = args.scenarios.split(",")
    variants = [("UKF (cv)", {"filter": "ukf"}), ("UKF (ct)", {"filter": "ukf", "motion": "ct"})]
    variants += [(f"PF, {n} particles", {"filter": "pf", "particles": int(n)}) for n in args.particles.split(",")]
    lines = [
        f"Scenarios {', '.join(scenarios)}; seeds {', '.join(map(str, seeds))}; simulator poses. Means over the runs; "
        "ms: tracker + target per frame, p50.",
        "",
        "| tracker | TT | IDS | swaps | MOTA | MOTP (m) | IDF1 | ms p50 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, over in variants:
        cfg = load_config(None, {"odometry": {"mode": "truth"}, "tracking": over})
        runs = [run_one(cfg, s, seed, args.frames) for s in scenarios for seed in seeds]

        def mean(k, runs=runs):
            v = [r[k] for r in runs if r.get(k) is not None]
            return float(np.mean(v)) if v else float("nan")

        row = (
            f"| {name} | {mean('tt'):.3f} | {sum(r['ids'] for r in runs)} | {sum(r['swaps'] for r in runs)} | "
            f"{mean('MOTA'):.3f} | {mean('MOTP_m'):.3f} | {mean('IDF1'):.3f} | {mean('track_target_ms_p50'):.2f} |"
        )
        print(row, flush=True)
        lines.append(row)
    text = "\n".join(lines) + "\n"
    if args.out:
        args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
