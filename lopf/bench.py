"""`lopf bench`: detection speed per stage (p50 / p95 ms per frame), against a baseline run in the same process
with the authors' settings (10,000 RANSAC iterations, outlier removal on the whole cloud, one cluster per
forward pass), and how the cost grows with the points (VLP-16, VLP-32C, HDL-64E presets)."""

from __future__ import annotations

import time

import numpy as np

from lopf.config import LopfConfig
from lopf.detection.detector import Detector
from lopf.detection.features import compute_features


def _p(values) -> dict:
    v = np.asarray(values, dtype=np.float64)
    return {"p50": float(np.median(v)), "p95": float(np.percentile(v, 95))} if len(v) else {"p50": None, "p95": None}


def time_ours(detector: Detector, frames) -> dict:
    """Per stage, the ground -> CNN total, and the CNN's µs per cluster; the first frame, run once untimed
    beforehand, warms the caches and the compiled loops."""
    if frames:
        detector.detect(frames[0].points)
    detector.reset()
    stages = {s: [] for s in Detector.STAGES}
    total, per_cluster, clusters, points = [], [], [], []
    for frame in frames:
        out = detector.detect(frame.points)
        for s in Detector.STAGES:
            stages[s].append(out.timings_ms.get(s, 0.0))
        total.append(sum(out.timings_ms.values()))
        k = len(out.clusters)
        clusters.append(k)
        points.append(len(frame))
        if k:
            per_cluster.append(out.timings_ms["cnn"] * 1e3 / k)
    return {
        "stages": {s: _p(v) for s, v in stages.items()},
        "total": _p(total),
        "cnn_us_per_cluster": _p(per_cluster),
        "clusters_per_frame": float(np.mean(clusters)),
        "points_per_frame": float(np.mean(points)),
    }


def time_authors(detector: Detector, frames) -> dict:
    """The same chain with the authors' settings: open3d RANSAC with 10,000 iterations on the frame, open3d's
    statistical outlier removal on the whole cloud, the CNN run on one cluster at a time."""
    import open3d as o3d

    total, ground_ms, sor_ms, cnn_ms = [], [], [], []
    for frame in frames:
        t0 = time.perf_counter()
        xyz = frame.xyz.astype(np.float64)
        r = np.linalg.norm(xyz, axis=1)
        keep = np.flatnonzero(np.isfinite(r) & (r >= detector.min_range) & (r <= detector.max_range))
        if len(keep) < 3:  # nothing to fit a plane to: open3d refuses, and nothing is timed
            continue
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz[keep]))
        t1 = time.perf_counter()
        _, inliers = pc.segment_plane(distance_threshold=0.12, ransac_n=3, num_iterations=10_000)
        t2 = time.perf_counter()
        _, kept = pc.remove_statistical_outlier(nb_neighbors=10, std_ratio=1.0)
        t3 = time.perf_counter()
        mask = np.zeros(len(keep), dtype=bool)
        mask[kept] = True
        mask[inliers] = False
        pts = frame.points[keep[mask]]
        seg = detector.segment(pts)  # our clusters, so that only the three settings differ
        k = len(seg.boxes.yaw)
        feats = compute_features(seg.xyz, seg.labels, k, detector.classifier.spec)
        t4 = time.perf_counter()
        for i in range(k):
            one = type(feats)(
                feats.f1[i : i + 1], feats.f2[i : i + 1], feats.f3[i : i + 1], feats.f4[i : i + 1], feats.f5[i : i + 1]
            )
            detector.classifier.person_probability(one)
        t5 = time.perf_counter()
        ground_ms.append((t2 - t1) * 1e3)
        sor_ms.append((t3 - t2) * 1e3)
        cnn_ms.append((t5 - t4) * 1e3)
        total.append((t5 - t0) * 1e3)
    return {
        "total": _p(total),
        "ransac_10000": _p(ground_ms),
        "sor_whole_cloud": _p(sor_ms),
        "cnn_one_by_one": _p(cnn_ms),
    }


def sim_frames(sensor: str, n: int, scenario: str = "cluttered-3", seed: int = 7) -> list:
    from lopf.sim.simulator import Simulation
    from lopf.sim.suite import make_scenario

    sim = Simulation(make_scenario(scenario, seed=seed, frames=n, sensor=sensor))
    return [sim.frame(i)[0] for i in range(n)]


def bench(
    cfg: LopfConfig,
    frames: list | None = None,
    n: int = 50,
    sensors=("vlp16", "vlp32c", "hdl64e"),
    baseline: bool = True,
    log=print,
) -> dict:
    detector = Detector.from_config(cfg)
    source = "given frames" if frames is not None else f"simulated cluttered-3, {n} frames"
    frames = frames if frames is not None else sim_frames("vlp16", n)
    log(f"timing lopf on {len(frames)} frames ({source})")
    ours = time_ours(detector, frames)
    out = {"source": source, "ours": ours}
    if baseline:
        log("timing the authors' settings on the same frames")
        authors = time_authors(detector, frames)
        out["authors"] = authors
        out["ratio_p50"] = authors["total"]["p50"] / ours["total"]["p50"] if ours["total"]["p50"] else None
    scaling = {}
    for sensor in sensors:
        log(f"timing lopf on simulated {sensor} frames")
        r = time_ours(Detector.from_config(cfg, classifier=detector.classifier), sim_frames(sensor, 12))
        scaling[sensor] = {
            "points_per_frame": r["points_per_frame"],
            "total": r["total"],
            "ms_per_10k_points": r["total"]["p50"] / r["points_per_frame"] * 1e4,
        }
    out["scaling"] = scaling
    return out


def table(result: dict) -> list[str]:
    o = result["ours"]
    lines = [
        f"source: {result['source']}; {o['points_per_frame']:.0f} points and {o['clusters_per_frame']:.1f} "
        f"clusters per frame",
        "",
        "| stage | p50 ms | p95 ms |",
        "|---|---|---|",
    ]
    for s, v in o["stages"].items():
        lines.append(f"| {s} | {v['p50']:.2f} | {v['p95']:.2f} |")
    lines.append(f"| **total (ground -> CNN)** | **{o['total']['p50']:.2f}** | **{o['total']['p95']:.2f}** |")
    c = o["cnn_us_per_cluster"]
    if c["p50"] is not None:
        lines.append(f"| CNN per cluster (batched), µs | {c['p50']:.0f} | {c['p95']:.0f} |")
    if "authors" in result:
        a = result["authors"]
        lines += [
            "",
            "| authors' settings (same frames) | p50 ms | p95 ms |",
            "|---|---|---|",
            f"| RANSAC, 10,000 iterations | {a['ransac_10000']['p50']:.2f} | {a['ransac_10000']['p95']:.2f} |",
            f"| outlier removal, whole cloud | {a['sor_whole_cloud']['p50']:.2f} | {a['sor_whole_cloud']['p95']:.2f} |",
            f"| CNN, one cluster per pass | {a['cnn_one_by_one']['p50']:.2f} | {a['cnn_one_by_one']['p95']:.2f} |",
            f"| **total** | **{a['total']['p50']:.2f}** | **{a['total']['p95']:.2f}** |",
            "",
            f"ratio (authors' / ours, p50): {result['ratio_p50']:.2f}",
        ]
    if result["scaling"]:
        lines += [
            "",
            "| sensor | points per frame | total p50 ms | p95 ms | ms per 10k points |",
            "|---|---|---|---|---|",
        ]
    for s, v in result["scaling"].items():
        lines.append(
            f"| {s} | {v['points_per_frame']:.0f} | {v['total']['p50']:.2f} | {v['total']['p95']:.2f} | "
            f"{v['ms_per_10k_points']:.2f} |"
        )
    return lines
