"""Build the cluster dataset: `python -m training.build --config configs/train/default.yaml`.

Simulated scenarios of the suite (each with a sensor drawn from `sensors`, a mount height, thinning of denser
sensors to 16 beams) and any labelled recordings of your own are cut into clusters by lopf's detector front
end, labelled, featurised and written to one .npz.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from lopf.config import load_config
from lopf.detection.detector import Detector
from training.config import DatasetConfig, load
from training.dataset import Augmenter, ClusterSet, decimate_to_vlp16, frame_clusters


def sim_job(args) -> ClusterSet:
    """Clusters of one (scenario, seed): a sensor and mount height drawn from the seed."""
    from lopf.sim.simulator import Simulation
    from lopf.sim.suite import make_scenario

    name, seed, group, cfg = args
    rng = np.random.default_rng([seed, group, 7])
    sensors, weights = zip(*cfg.sensors.items(), strict=True)
    sensor = str(rng.choice(sensors, p=np.asarray(weights) / sum(weights)))
    mount = float(rng.uniform(*cfg.mount_height_m))
    sim = Simulation(make_scenario(name, seed=seed, sensor=sensor, mount_height_m=mount))
    detector = Detector.from_config(load_config(overrides=cfg.lopf), front_end_only=True)
    augmenter = Augmenter(rng)
    sets = []
    for i in range(0, min(sim.spec.frames, cfg.frames * cfg.every), cfg.every):
        frame, _ = sim.frame(i)
        points = frame.points
        if sensor != "vlp16" and rng.random() < cfg.decimate:
            points = decimate_to_vlp16(points)
        sets.append(frame_clusters(detector, points, "instances", group, augmenter, cfg.copies, cfg.piece_ratio))
    out = ClusterSet.concat(sets)
    out.meta = {"jobs": [(name, seed, sensor, round(mount, 3))]}
    return out


def recording_job(args) -> ClusterSet:
    """Clusters of a labelled recording of your own (boxes; a cluster is a person when most of its points lie
    in a person box)."""
    from lopf.io import open_source
    from lopf.io.labels import read_labels

    source, labels_path, group, cfg = args
    rng = np.random.default_rng(group)
    src = open_source(source)
    names = [p.name for p in src.files] if hasattr(src, "files") else [f"{i:06d}" for i in range(src.n_frames)]
    labels = read_labels(labels_path, names)
    detector = Detector.from_config(load_config(overrides=cfg.lopf), front_end_only=True)
    sets = []
    for frame in src:
        lf = labels.get(frame.index)
        if lf is None:
            continue
        sets.append(
            frame_clusters(
                detector, frame.points, lf.objects, group, Augmenter(rng), cfg.copies, cfg.piece_ratio, lf.in_view
            )
        )
    return ClusterSet.concat(sets)


def build(cfg: DatasetConfig, log=print) -> ClusterSet:
    from lopf.sim.suite import SUITE

    names = list(SUITE) if cfg.scenarios == ["all"] else cfg.scenarios
    jobs = [(name, seed, k * 1000 + seed, cfg) for k, name in enumerate(names) for seed in cfg.seeds]
    rec_jobs = [(r["source"], r["labels"], 10**6 + k, cfg) for k, r in enumerate(cfg.recordings)]
    t0 = time.perf_counter()
    sets, meta = [], []
    with ProcessPoolExecutor(max_workers=cfg.workers) as pool:
        for k, cs in enumerate(pool.map(sim_job, jobs)):
            sets.append(cs)
            meta += cs.meta.get("jobs", [])
            log(
                f"  {k + 1}/{len(jobs)} {jobs[k][0]} seed {jobs[k][1]}: {len(cs)} clusters "
                f"({int(cs.y.sum())} people), {time.perf_counter() - t0:.0f} s"
            )
        for cs in pool.map(recording_job, rec_jobs):
            sets.append(cs)
    out = ClusterSet.concat(sets)
    out.meta = {"jobs": meta, "copies": cfg.copies}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=Path("configs/train/default.yaml"))
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    cfg = load(args.config)
    data = build(cfg.dataset)
    out = args.out or Path(cfg.dataset.out)
    data.save(out)
    print(f"wrote {len(data)} clusters ({int(data.y.sum())} people) to {out}")


if __name__ == "__main__":
    main()
