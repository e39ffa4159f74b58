"""The re-identifier's shipped negatives: `python -m training.reid_negatives [--out lopf/data/reid_negatives.npz]`.

Clusters that the detector might take for the target when it is lost, collected in the simulator on seeds
that neither training nor evaluation uses: things that look like people (the clusters of things whose person
probability is highest) and people of every build and clothing. With them the re-identifier can be trained as
soon as the target has given a few samples, before any other person has been seen.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from lopf.config import LopfConfig
from lopf.detection.detector import Detector
from lopf.sim.simulator import Simulation
from lopf.sim.suite import make_scenario
from lopf.tracking.reid import reid_vector, shipped_negatives
from training.dataset import cluster_labels_by_instance

SCENARIOS = ("cluttered-4", "crowd", "campus-follow", "vibration", "room-single", "crossing", "leave-reenter")
SEEDS = (900, 901)


def collect(frames: int = 60, every: int = 5, per_kind: int = 300, log=print) -> dict:
    detector = Detector.from_config(LopfConfig())
    things, people = [], []
    for name in SCENARIOS:
        for seed in SEEDS:
            sim = Simulation(make_scenario(name, seed=seed))
            detector.reset()
            for i in range(0, min(frames * every, sim.spec.frames), every):
                frame, _ = sim.frame(i)
                out = detector.detect(frame.points)
                cl = out.clusters
                if not len(cl):
                    continue
                member = np.flatnonzero(cl.labels >= 0)
                y, _ = cluster_labels_by_instance(frame.points[member], cl.labels[member], len(cl))
                for k in range(len(cl)):
                    d = cl.detection(k)
                    (people if y[k] else things).append((float(cl.score[k]), reid_vector(d)))
        log(f"  {name}: {len(things)} things, {len(people)} people so far")
    rng = np.random.default_rng(0)
    things.sort(key=lambda sv: -sv[0])  # the most person-like things
    hard = [v for _, v in things[:per_kind]]
    pick = rng.choice(len(people), size=min(per_kind, len(people)), replace=False)
    crowd = [people[i][1] for i in pick]
    features = np.array(hard + crowd, dtype=np.float32)
    kind = np.array(["thing"] * len(hard) + ["person"] * len(crowd))
    return {"features": features, "kind": kind}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=shipped_negatives())
    ap.add_argument("--per-kind", type=int, default=300)
    args = ap.parse_args()
    data = collect(per_kind=args.per_kind)
    np.savez_compressed(args.out, **data)
    print(f"wrote {len(data['features'])} negatives to {args.out} ({args.out.stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    main()
