#!/usr/bin/env python3
"""The detector on the real labelled frames of ../shared/data: KITTI (HDL-64E) and nuScenes (HDL-32E), each as
recorded and thinned to a VLP-16's 16 beams; and, for the unlabelled real VLP-16 captures, how many people it
reports per frame. Prints markdown (or --json).

    python scripts/eval_real.py [--data ../shared/data] [--checkpoint FILE] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from lopf.config import LopfConfig
from lopf.detection.detector import Detector
from lopf.eval.detection import DetectionMetrics
from lopf.io import open_source
from lopf.io.labels import read_labels

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # training/ lies beside lopf/ in the repository
from training.dataset import decimate_to_vlp16  # noqa: E402

ROOT = Path(__file__).resolve().parents[2] / "shared" / "data"


def labelled_sets(data: Path):
    kitti = data / "kitti-object-openpcdet-pr653" / "training"
    if kitti.exists():
        yield "KITTI (HDL-64E, 1.73 m)", kitti / "velodyne", kitti
    nus = data / "nuscenes-mini-frame-mmdet3d"
    if nus.exists():
        yield "nuScenes (HDL-32E, 1.84 m)", nus, nus / "annotations_lidar_frame.json"


def evaluate(detector: Detector, source: Path, labels_path: Path, thin: bool) -> dict:
    src = open_source(source)
    labels = read_labels(labels_path, [p.name for p in src.files])
    metrics = DetectionMetrics()
    for frame in src:
        points = decimate_to_vlp16(frame.points) if thin else frame.points
        detector.reset()
        out = detector.detect(points)
        xyz = np.stack([points["x"], points["y"], points["z"]], 1)
        metrics.add(xyz, out.clusters, labels.get(frame.index))
    return metrics.summary()


def unlabelled(detector: Detector, data: Path) -> list[dict]:
    rows = []
    for name, path in (
        ("VeloView VLP-16 (indoor, 20 Hz)", "veloview-testing-pcap/vlp-16-test-90deg-1-50-frames.pcap"),
        ("nebula VLP-16 bag (indoor, dual return)", "nebula-vlp16-ros2bag/vlp16_rosbag2"),
        ("rust-lidar-utils VLP-16 (outdoor)", "rust-lidar-utils-velodyne-pcap/velodyne_vlp16.pcap"),
    ):
        if not (data / path).exists():
            continue
        detector.reset()
        counts = [len(detector.detect(f.points).detections) for f in open_source(data / path) if len(f) > 5000]
        rows.append({"capture": name, "frames": len(counts), "people_per_frame": float(np.mean(counts))})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=ROOT)
    ap.add_argument("--checkpoint", default="", help="a detector checkpoint (default: the one shipped with lopf)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    import logging

    logging.disable(logging.WARNING)
    detector = Detector.from_config(LopfConfig(classifier={"checkpoint": args.checkpoint}))
    rows = []
    for name, source, labels in labelled_sets(args.data):
        for thin in (False, True):
            s = evaluate(detector, source, labels, thin)
            rows.append({"set": name, "beams": "16 (thinned)" if thin else "all", **s})
    extra = unlabelled(detector, args.data)
    if args.json:
        print(json.dumps({"labelled": rows, "unlabelled": extra}, indent=2, default=float))
        return
    f = lambda v: "n/a" if v is None else f"{v:.3f}"  # noqa: E731
    print("| set | beams | frames | people (≥ 10 points) | detections | precision (PPV) | recall | P_LCAS | e (m) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['set']} | {r['beams']} | {r['frames']} | {r['people']} | {r['detections']} | {f(r['PPV'])} | "
            f"{f(r['recall'])} | {f(r['P_LCAS'])} | {f(r['e_m'])} |"
        )
    if extra:
        print("\n| unlabelled real capture | frames | people reported per frame |\n|---|---|---|")
        for r in extra:
            print(f"| {r['capture']} | {r['frames']} | {r['people_per_frame']:.2f} |")


if __name__ == "__main__":
    main()
