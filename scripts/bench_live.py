"""The live path under load: a capture replayed over UDP on 127.0.0.1 into `lopf live` at 1x and 2x.

For each stream and rate: packets sent and received, packets the receiver found missing, whether the rotations
it assembled are the offline decoding's (packet for packet), rotations processed and dropped, and the latency
from the last packet of a rotation to its command (p50, p95). Streams: a simulated VLP-16 at 10 Hz (a person
walking ahead of the robot; odometry on), and the real VLP-16 captures in ../shared/data when present.

    python scripts/bench_live.py [--seconds 20] [--odometry kiss_icp] [--json]
"""

from __future__ import annotations

import argparse
import csv
import json
import socket
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

from lopf.config import load_config
from lopf.io.pcap import PcapSource, iter_udp
from lopf.live import LiveOptions, LiveRun
from lopf.sensors import get_sensor
from lopf.sim.record import record
from lopf.sim.suite import make_scenario

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
REAL = ["veloview-testing-pcap/vlp-16-test-90deg-1-50-frames.pcap"]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def one(path: Path, rate: float, odometry: str, work: Path) -> dict:
    sensor = get_sensor("vlp16", packets=True)
    offline = [len(r.packets) for r in PcapSource(path, sensor).rotations()]
    n_data = sum(1 for d in iter_udp(path) if d.dst_port == 2368)
    stamps = [d.stamp_ns for d in iter_udp(path)]
    length_s = (stamps[-1] - stamps[0]) * 1e-9
    port = free_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as cmd_rx:
        cmd_rx.bind(("127.0.0.1", 0))
        cfg = load_config(None, {"odometry": {"mode": odometry}})
        folder = work / f"live_{port}"
        folder.mkdir()
        opts = LiveOptions("127.0.0.1", port, None, ("127.0.0.1", cmd_rx.getsockname()[1]), length_s / rate + 2.0)
        opts.status = False
        run = LiveRun(cfg, sensor, opts, folder)
        out: dict = {}
        t = threading.Thread(target=lambda: out.update(run.run()))
        t.start()
        run.ready.wait(120)
        # the replay in a process of its own, as a sensor is: it must not share the pipeline's interpreter
        proc = subprocess.run(
            [sys.executable, "-m", "lopf", "replay", str(path), "--to", f"127.0.0.1:{port}", "--rate", str(rate)],
            capture_output=True,
            text=True,
            check=True,
        )
        sent = int(proc.stdout.split("sent ")[1].split()[0])
        t.join()
    live = out["live"]
    with open(folder / "frames.csv") as f:
        step = [float(row["total_ms"]) for row in csv.DictReader(f)]
    return {
        "stream": path.name,
        "rate": rate,
        "sent": sent,
        "received": live["data_packets"],
        "in_capture": n_data,
        "missing": live["lost_packets"],
        "rotations_as_offline": run.stats.rotation_packets == offline,
        "rotations": live["rotations"],
        "processed": live["processed_rotations"],
        "dropped": live["dropped_rotations"],
        "latency_ms_p50": live["latency_ms_p50"],
        "latency_ms_p95": live["latency_ms_p95"],
        "step_ms_p50": float(np.median(step)) if step else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="length of the simulated stream")
    ap.add_argument("--odometry", default="kiss_icp")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="lopf-bench-live-") as tmp:
        work = Path(tmp)
        spec = make_scenario("standing", seed=5, frames=int(args.seconds * 10))
        streams = [record(spec, work / "sim", "pcap")]
        streams += [SHARED / p for p in REAL if (SHARED / p).is_file()]
        for path in streams:
            for rate in (1.0, 2.0):
                rows.append(one(path, rate, args.odometry, work))
                if not args.json:
                    print(rows[-1], flush=True)
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(
        "\n| stream | rate | packets sent / received | missing | rotations as offline | processed / dropped | "
        "latency p50 / p95 (ms) | of which the pipeline's step, p50 (ms) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['stream']} | {r['rate']:g}x | {r['sent']} / {r['received']} | {r['missing']} | "
            f"{'yes' if r['rotations_as_offline'] else 'no'} | {r['processed']} / {r['dropped']} | "
            f"{r['latency_ms_p50']:.1f} / {r['latency_ms_p95']:.1f} | {r['step_ms_p50']:.1f} |"
        )


if __name__ == "__main__":
    main()
