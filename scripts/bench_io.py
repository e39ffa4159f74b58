#!/usr/bin/env python3
"""Reading speed: scans per second from a Velodyne pcap, ROS bags and a PCD folder, with baselines run in the
same process (velodyne-decoder on the pcap, rosbags' own deserialisation for bags, open3d for PCDs).

    python scripts/bench_io.py [--seconds 20] [--json]

The stream is a simulated VLP-16 at 10 Hz (single return, about 29k points per rotation), written once as a
pcap and converted to the other formats. The real VLP-16 capture of ../shared/data is timed too when present.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from lopf.io import open_source
from lopf.io.pcap import write_pcap
from lopf.io.velodyne import encode_packets
from lopf.io.writers import write_frames
from lopf.sensors import VLP16

REAL_VLP16 = (
    Path(__file__).resolve().parents[2] / "shared/data/veloview-testing-pcap/vlp-16-test-90deg-1-50-frames.pcap"
)


def synthetic_capture(path: Path, seconds: float, rate_hz: float = 10.0) -> None:
    """A VLP-16 spinning at rate_hz inside a room: ranges from a smooth wall profile, 5% no-returns."""
    rng = np.random.default_rng(0)
    n_packets = int(seconds * 1e6 / (12 * VLP16.block_duration_us))
    t_us = np.arange(12 * n_packets) * VLP16.block_duration_us
    az = np.mod(t_us * rate_hz * 1e-6 * 36000.0, 36000.0)
    wall = 6.0 + 3.0 * np.sin(np.radians(az / 100.0) * 3)[:, None]
    elev = np.radians(np.tile(VLP16.elevations_deg, 2))
    dist = np.where(elev < 0, np.minimum(wall, 0.9 / np.sin(-np.minimum(elev, -1e-3))), wall)
    dist = dist * (1 + rng.normal(0, 0.002, dist.shape))
    dist[rng.random(dist.shape) < 0.05] = 0.0
    payloads = encode_packets(VLP16, az, dist, rng.integers(0, 100, dist.shape), t_us[::12])
    write_pcap(
        path, [(1_700_000_000 * 10**9 + int(t * 1000), 2368, p) for t, p in zip(t_us[::12], payloads, strict=True)]
    )


def timed(items: Iterable) -> tuple[list[float], int]:
    """ms per item of an iterator (the time to produce it) and the points it yielded."""
    out, points = [], 0
    it = iter(items)
    while True:
        t0 = time.perf_counter()
        item = next(it, None)
        if item is None:
            return out, points
        out.append((time.perf_counter() - t0) * 1e3)
        points += len(item)


def stats(ms: list[float], points: int) -> dict:
    return {
        "scans": len(ms),
        "points_per_scan": points / max(len(ms), 1),
        "p50_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "scans_per_s": len(ms) / (sum(ms) / 1e3),
    }


def velodyne_decoder_pcap(path: Path) -> Callable[[], Iterable] | None:
    try:
        import velodyne_decoder as vd
    except ImportError:
        return None

    def run():
        cfg = vd.Config()
        cfg.model = vd.Model.VLP16
        return (p for _, p in vd.read_pcap(str(path), cfg))

    return run


def rosbags_deserialize(path: Path) -> Callable[[], Iterable]:
    def run():
        from rosbags.highlevel import AnyReader

        reader = AnyReader([path])
        reader.open()
        return (reader.deserialize(raw, c.msgtype).data for c, _, raw in reader.messages())

    return run


def open3d_pcd(folder: Path) -> Callable[[], Iterable]:
    def run():
        import open3d as o3d

        return (o3d.t.io.read_point_cloud(str(p)).point.positions.numpy() for p in sorted(folder.glob("*.pcd")))

    return run


def bench(seconds: float) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        pcap = tmp / "vlp16.pcap"
        synthetic_capture(pcap, seconds)
        write_frames(open_source(pcap), tmp / "frames.bag")
        write_frames(open_source(pcap), tmp / "frames.mcap")
        write_frames(open_source(pcap), tmp / "pcd")
        cases = [
            ("pcap (simulated VLP-16, 10 Hz)", pcap, velodyne_decoder_pcap(pcap), "velodyne-decoder"),
            (
                "ROS 1 bag of PointCloud2",
                tmp / "frames.bag",
                rosbags_deserialize(tmp / "frames.bag"),
                "rosbags deserialise",
            ),
            (
                "ROS 2 mcap bag of PointCloud2",
                tmp / "frames",
                rosbags_deserialize(tmp / "frames"),
                "rosbags deserialise",
            ),
            ("PCD folder (binary)", tmp / "pcd", open3d_pcd(tmp / "pcd"), "open3d read_point_cloud"),
        ]
        if REAL_VLP16.exists():
            cases.insert(1, ("pcap (real VLP-16, VeloView, 20 Hz)", REAL_VLP16, None, ""))
        for name, path, baseline, base_name in cases:
            ours = stats(*timed(open_source(path)))
            row = {"input": name, **ours}
            if baseline is not None:
                base = stats(*timed(baseline()))
                row.update(
                    baseline=base_name,
                    baseline_p50_ms=base["p50_ms"],
                    baseline_scans_per_s=base["scans_per_s"],
                    ratio_p50=ours["p50_ms"] / base["p50_ms"],
                )
            rows.append(row)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="length of the simulated stream")
    ap.add_argument("--json", action="store_true", help="print JSON")
    args = ap.parse_args()
    import logging

    logging.disable(logging.WARNING)  # the real capture's product-byte warning
    rows = bench(args.seconds)
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print("| input | scans | points/scan | p50 ms | p95 ms | scans/s | baseline | baseline p50 ms | ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        base = f"{r['baseline']} | {r['baseline_p50_ms']:.2f} | {r['ratio_p50']:.2f}" if "baseline" in r else "| |"
        print(
            f"| {r['input']} | {r['scans']} | {r['points_per_scan']:.0f} | {r['p50_ms']:.2f} | {r['p95_ms']:.2f} "
            f"| {r['scans_per_s']:.0f} | {base} |"
        )


if __name__ == "__main__":
    main()
