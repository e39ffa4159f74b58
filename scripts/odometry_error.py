"""KISS-ICP against the simulator's poses (at each frame's stamp, its first point): the xy error of the sensor's
position (RMS, max, at the end) and of its heading (median, max) over a scenario, registering all points, only
those the detector does not call ground, or those plus a thinned share of the ground; each sweep levelled by its
ground first (`odometry.level`; --no-level: as it is). Prints markdown (or --json).

    python scripts/odometry_error.py [--scenarios campus-follow,cluttered-3,vibration] [--seeds 2000] [--frames 150]
        [--no-deskew] [--no-level]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from lopf.config import LopfConfig
from lopf.detection.detector import Detector
from lopf.odometry import Registration
from lopf.sim.simulator import Simulation
from lopf.sim.suite import make_scenario

VARIANTS = {  # the points registered, of all and those the detector calls ground
    "all points": lambda ground: None,
    "no ground": lambda ground: ~ground,
    "ground thinned to 1/50": lambda ground: ~ground | (np.arange(len(ground)) % 50 == 0),
}


def errors(scenario: str, seed: int, frames: int, deskew: bool = True, level: bool = True) -> dict:
    sim = Simulation(make_scenario(scenario, seed=seed, frames=frames))
    frames_ = [sim.frame(i)[0] for i in range(min(frames, sim.spec.frames))]
    detector = Detector.from_config(LopfConfig(), front_end_only=True)
    ground = [detector.segment(f.points).ground for f in frames_]
    start = np.linalg.inv(frames_[0].T_world_sensor)
    out = {}
    for name, keep in VARIANTS.items():
        registration = Registration(LopfConfig().odometry.model_copy(update={"deskew": deskew, "level": level}))
        err, heading = [], []
        for frame, g in zip(frames_, ground, strict=True):
            truth = start @ frame.T_world_sensor
            pose = registration.register_points(frame.points, frame.stamp_ns, frame.index, keep(g), g)
            err.append(float(np.linalg.norm(truth[:2, 3] - pose[:2, 3])))
            turn = np.arctan2(pose[1, 0], pose[0, 0]) - np.arctan2(truth[1, 0], truth[0, 0])
            heading.append(abs(float(np.degrees(np.angle(np.exp(1j * turn))))))
        out[name] = {
            "rms_m": float(np.sqrt(np.mean(np.square(err)))),
            "max_m": max(err),
            "end_m": err[-1],
            "heading_median_deg": float(np.median(heading)),
            "heading_max_deg": max(heading),
            "failures": registration.failures,
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default="campus-follow,cluttered-3,vibration")
    ap.add_argument("--seeds", default="2000")
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--no-deskew", action="store_true", help="register without KISS-ICP's deskewing")
    ap.add_argument("--no-level", action="store_true", help="register sweeps as they are, not levelled")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    for scenario in args.scenarios.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            rows.append(
                {
                    "scenario": scenario,
                    "seed": seed,
                    **errors(scenario, seed, args.frames, not args.no_deskew, not args.no_level),
                }
            )
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(
        "| scenario | seed | "
        + " | ".join(f"{v}: RMS / max / end (m), heading median / max (°), failures" for v in VARIANTS)
        + " |"
    )
    print("|---|---|" + "---|" * len(VARIANTS))
    for r in rows:
        cells = [
            f"{r[v]['rms_m']:.2f} / {r[v]['max_m']:.2f} / {r[v]['end_m']:.2f}, "
            f"{r[v]['heading_median_deg']:.1f} / {r[v]['heading_max_deg']:.1f}, {r[v]['failures']}"
            for v in VARIANTS
        ]
        print(f"| {r['scenario']} | {r['seed']} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
