"""The closed-loop demo (`lopf demo`) over several seeds of its scene: the following figures seed by seed, as a
markdown table, and how many seeds meet the goal (following-distance error RMS ≤ 0.25 m, the target never
swapped). One seed can be kind; fresh seeds are what counts. Each seed writes its results folder under --out.

    python scripts/demo_seeds.py [--seeds 0-7] [--seconds 40] [--jobs 2] [--out results] [--json]

--seeds takes a range (0-7) or a list (0,3,9).
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

GOAL_RMS_M = 0.25


def seed_list(text: str) -> list[int]:
    if "-" in text.strip("-"):
        lo, hi = (int(x) for x in text.split("-", 1))
        return list(range(lo, hi + 1))
    return [int(x) for x in text.split(",") if x.strip()]


def one(seed: int, seconds: float, out: Path) -> dict:
    from lopf.following.demo import run_demo
    from lopf.io.results import new_results_dir

    folder = new_results_dir(out, f"demo-seed{seed}")
    m = run_demo(folder, seconds, seed)
    t, f = m["tracking"], m["following"]
    return {
        "seed": seed,
        "tt": t["tt"],
        "ids": t["ids"],
        "swaps": t["swaps"],
        "error_mean_m": f["following_error_mean_m"],
        "error_rms_m": f["following_error_rms_m"],
        "min_distance_target_m": f["min_distance_target_m"],
        "time_lost_s": f["time_lost_s"],
        "commands": f["commands"],
        "folder": str(folder),
    }


def meets(row: dict) -> bool:
    return row["swaps"] == 0 and row["error_rms_m"] is not None and row["error_rms_m"] <= GOAL_RMS_M


def markdown(rows: list[dict]) -> str:
    def num(v, fmt="{:.3f}"):
        return "n/a" if v is None else fmt.format(v)

    lines = [
        "| seed | TT | ids | swaps | following error mean / RMS (m) | min. distance (m) | time lost (s) | commands |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        commands = ", ".join(f"{k} {v}" for k, v in sorted(r["commands"].items()))
        lines.append(
            f"| {r['seed']} | {num(r['tt'])} | {r['ids']} | {r['swaps']} | {num(r['error_mean_m'])} / "
            f"{num(r['error_rms_m'])} | {num(r['min_distance_target_m'], '{:.2f}')} | {r['time_lost_s']:.1f} | "
            f"{commands} |"
        )
    good = sum(meets(r) for r in rows)
    lines += ["", f"{good} of {len(rows)} seeds meet the goal (RMS ≤ {GOAL_RMS_M} m, no swap)."]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0-7", help="a range (0-7) or a list (0,3,9)")
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--jobs", type=int, default=2, help="seeds run at once, each in its own process")
    ap.add_argument("--out", type=Path, default=Path("results"))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    try:
        seeds = seed_list(args.seeds)
    except ValueError:
        ap.error(f"--seeds: {args.seeds!r} is not a range (0-7) or a list of seeds (0,3,9)")
    if not seeds:
        ap.error("--seeds: no seed given")
    with ProcessPoolExecutor(max_workers=max(1, args.jobs), mp_context=get_context("spawn")) as pool:
        rows = list(pool.map(one, seeds, [args.seconds] * len(seeds), [args.out] * len(seeds)))
    print(json.dumps(rows, indent=2) if args.json else markdown(rows))


if __name__ == "__main__":
    main()
