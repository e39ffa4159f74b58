#!/usr/bin/env python3
"""The shipped detector on simulated VLP-16 scenarios it was not trained on (fresh seeds): precision and recall
within 15 m, by range, standing against walking people, the close partial views a follower sees (1-2 m), and
pairs side by side. Prints markdown (or --json).

    python scripts/eval_detection.py [--seeds 100 101] [--frames 60] [--every 5] [--checkpoint FILE] [--config FILE]
        [--json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from lopf.config import LopfConfig, load_config
from lopf.detection.detector import Detector
from lopf.errors import ConfigError
from lopf.eval.detection import DetectionMetrics
from lopf.io.labels import label_frame
from lopf.sim.simulator import Simulation
from lopf.sim.suite import SUITE, make_scenario


class Found:
    """Recall of people within 15 m, split by a property of each labelled person."""

    def __init__(self):
        self.n, self.hit = {}, {}

    def add(self, key: str, found: bool) -> None:
        self.n[key] = self.n.get(key, 0) + 1
        self.hit[key] = self.hit.get(key, 0) + int(found)

    def summary(self) -> dict:
        return {k: {"people": self.n[k], "recall": self.hit[k] / self.n[k]} for k in sorted(self.n)}


def person_found(xyz, clusters, box) -> bool:
    inside = box.contains(xyz) & (clusters.labels >= 0)
    if not inside.any():
        return False
    counts = np.bincount(clusters.labels[clusters.labels >= 0], minlength=len(clusters))
    hits = np.bincount(clusters.labels[inside], minlength=len(clusters))
    return bool(np.any(clusters.is_person & (hits * 2 > counts)))


def evaluate(seeds, frames: int, every: int, log=print, config: LopfConfig | None = None) -> dict:
    detector = Detector.from_config(config or LopfConfig())
    within, overall = DetectionMetrics(max_range_m=15.0), DetectionMetrics()
    split = Found()
    per_scenario = {}
    for name in SUITE:
        m = DetectionMetrics(max_range_m=15.0)
        for seed in seeds:
            sim = Simulation(make_scenario(name, seed=seed))
            detector.reset()
            for i in range(0, min(frames * every, sim.spec.frames), every):
                frame, record = sim.frame(i)
                label = label_frame(record)
                out = detector.detect(frame.points)
                xyz = frame.xyz
                for metrics in (within, overall, m):
                    metrics.add(xyz, out.clusters, label)
                t = i / sim.spec.rate_hz
                for person, box in zip(sim.world.people, [b for b in label.objects if b.is_person], strict=True):
                    n_pts = int(box.contains(xyz).sum())
                    d = float(np.hypot(*box.center_m[:2]))
                    if n_pts < 10 or d > 15:
                        continue
                    found = person_found(xyz, out.clusters, box)
                    _, speed, _ = person.path.state(t)
                    split.add("standing" if speed[0] < 0.05 else "walking", found)
                    split.add("1-2 m (a slice of the body)" if d < 2 else "2-15 m (more of the body)", found)
                    if name == "side-by-side":
                        split.add("side by side (each of the pair)", found)
        per_scenario[name] = m.summary()
        s = per_scenario[name]
        log(f"  {name}: PPV {s['PPV']}, recall {s['recall']}")
    return {
        "seeds": list(seeds),
        "within_15m": within.summary(),
        "all": overall.summary(),
        "split": split.summary(),
        "scenarios": per_scenario,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[100, 101])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("--checkpoint", default="", help="a detector checkpoint (default: the one shipped with lopf)")
    ap.add_argument("--config", default=None, help="a lopf config file for the detector (default: lopf's defaults)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    log = (lambda *_: None) if args.json else print
    try:
        config = load_config(args.config, {"classifier": {"checkpoint": args.checkpoint}} if args.checkpoint else None)
    except ConfigError as err:
        raise SystemExit(f"error: {err}") from None
    r = evaluate(args.seeds, args.frames, args.every, log=log, config=config)
    if args.json:
        print(json.dumps(r, indent=2))
        return
    f = lambda v: "n/a" if v is None else f"{v:.3f}"  # noqa: E731
    w = r["within_15m"]
    print(
        f"\nWithin 15 m, {w['frames']} frames of {len(SUITE)} scenarios, seeds {r['seeds']}: precision (PPV) "
        f"{f(w['PPV'])}, recall {f(w['recall'])}, cluster accuracy (ACC) {f(w['ACC'])}, P_LCAS {f(w['P_LCAS'])}, "
        f"e {f(w['e_m'])} m\n"
    )
    print("| range | precision | recall | ACC |\n|---|---|---|---|")
    for band, s in r["all"]["by_range"].items():
        print(f"| {band} | {f(s['PPV'])} | {f(s['recall'])} | {f(s['ACC'])} |")
    print("\n| people within 15 m | people | recall |\n|---|---|---|")
    for k, s in r["split"].items():
        print(f"| {k} | {s['people']} | {s['recall']:.3f} |")
    print("\n| scenario | precision | recall |\n|---|---|---|")
    for k, s in r["scenarios"].items():
        print(f"| {k} | {f(s['PPV'])} | {f(s['recall'])} |")


if __name__ == "__main__":
    main()
