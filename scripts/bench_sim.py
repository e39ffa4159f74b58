#!/usr/bin/env python3
"""Simulator speed: ms per frame (p50, p95) and frames per second for each scenario, against a baseline run in
the same process: one open3d raycast of all the sweep's rays into the scenario's static scene (the least any
raycasting simulator of that scene must do). Then the wall time to write a 600-frame scenario as PCD.

    python scripts/bench_sim.py [--frames 30] [--sensor vlp16] [--write 600] [--json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from lopf.sim.record import record
from lopf.sim.simulator import Simulation
from lopf.sim.suite import SUITE, make_scenario


def bench_scenario(name: str, frames: int, sensor: str) -> dict:
    sim = Simulation(make_scenario(name, seed=0, sensor=sensor))
    sim.frame(0)  # builds the static scene
    ms, points = [], []
    for i in range(1, frames + 1):
        t0 = time.perf_counter()
        frame, _ = sim.frame(i)
        ms.append((time.perf_counter() - t0) * 1e3)
        points.append(len(frame))
    lidar = sim.lidar
    cols = lidar.rotation_columns(1)
    t = cols[:, None] * lidar.period_s + lidar._laser_s[None, :]
    az = 2 * np.pi * lidar.rate_hz * t
    el = lidar._el
    d = np.stack([np.cos(el) * np.cos(az), -np.cos(el) * np.sin(az), np.broadcast_to(np.sin(el), az.shape)], -1)
    d = d.reshape(-1, 3)
    T = sim.robot.T_world_sensor(0.1)
    origin = np.broadcast_to(T[:3, 3], d.shape)
    base = []
    for _ in range(frames):
        t0 = time.perf_counter()
        sim.world.static_scene.cast(origin, d @ T[:3, :3].T)
        base.append((time.perf_counter() - t0) * 1e3)
    return {
        "scenario": name,
        "people": len(sim.spec.people),
        "points_per_frame": float(np.median(points)),
        "p50_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "frames_per_s": 1e3 / float(np.median(ms)),
        "baseline_p50_ms": float(np.median(base)),
        "ratio_p50": float(np.median(ms) / np.median(base)),
    }


def bench_write(n: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        record(make_scenario("room-single", seed=0, frames=n), Path(tmp) / "out", "pcd")
        wall = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in (Path(tmp) / "out").iterdir())
    return {"frames": n, "wall_s": wall, "frames_per_s": n / wall, "mb": size / 1e6}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--sensor", default="vlp16")
    ap.add_argument("--scenarios", nargs="*", default=list(SUITE))
    ap.add_argument("--write", type=int, default=600, help="frames of room-single written as PCD (0: skip)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = [bench_scenario(name, args.frames, args.sensor) for name in args.scenarios]
    write = bench_write(args.write) if args.write else None
    if args.json:
        print(json.dumps({"sensor": args.sensor, "scenarios": rows, "write": write}, indent=2))
        return
    print(f"sensor {args.sensor}, {args.frames} frames per scenario")
    print("| scenario | people | points/frame | p50 ms | p95 ms | frames/s | baseline raycast p50 ms | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['scenario']} | {r['people']} | {r['points_per_frame']:.0f} | {r['p50_ms']:.1f} | "
            f"{r['p95_ms']:.1f} | {r['frames_per_s']:.0f} | {r['baseline_p50_ms']:.1f} | {r['ratio_p50']:.1f} |"
        )
    if write:
        print(
            f"\nroom-single, {write['frames']} frames written as PCD: {write['wall_s']:.1f} s "
            f"({write['frames_per_s']:.0f} frames/s, {write['mb']:.0f} MB)"
        )


if __name__ == "__main__":
    main()
