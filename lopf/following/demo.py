"""`lopf demo`: the whole system in the closed loop. A simulated VLP-16 on a robot that lopf drives follows
one of three people through a furnished room (the others walk across, pass between robot and target, and the
furniture hides people); KISS-ICP gives the ego-motion. Writes a results folder as `lopf run` does, with
`run.rrd` and the metrics: TT, ids, swaps, following-distance error, minimum distance, time lost, fps,
latency."""

from __future__ import annotations

import time
from pathlib import Path

from lopf.config import dump_config, load_config
from lopf.eval.tracking import TrackingMetrics
from lopf.following.closed_loop import LATENCY_S, closed_loop_sim, run_closed_loop
from lopf.io.labels import label_frame
from lopf.io.results import ResultsWriter
from lopf.pipeline import Follower
from lopf.sim.suite import make_scenario
from lopf.viz import make_visualizer

SCENARIO = "cluttered-3"


def run_demo(
    folder: Path,
    seconds: float = 40.0,
    seed: int = 0,
    odometry: str = "kiss_icp",
    latency_s: float | None = LATENCY_S,
    progress=None,
) -> dict:
    """The demo scene followed in the closed loop; a command acts `latency_s` after its sweep (None: after the
    time this machine took for the step, which makes runs differ)."""
    cfg = load_config(None, {"odometry": {"mode": odometry}})
    spec = make_scenario(SCENARIO, seed=seed, frames=int(round(seconds * 10)))
    (folder / "scenario.yaml").write_text(spec.dump())  # the scene (its robot is driven by lopf instead)
    sim = closed_loop_sim(spec)
    if odometry != "truth":
        truth_frame = sim.frame

        def frame(i):  # lopf finds the robot's motion itself
            f, rec = truth_frame(i)
            f.T_world_sensor = None
            return f, rec

        sim.frame = frame
    follower = Follower.from_config(cfg)
    writer = ResultsWriter(folder, dump_config(cfg), Follower.STAGES)
    viz = make_visualizer(folder / "run.rrd", cfg.viz)
    tracking = TrackingMetrics()

    def on_frame(f, record, result):
        writer.write(result, 0.0)
        viz.log_frame(f, result)
        tracking.add(result, label_frame(record))
        if progress:
            progress(1)

    t0 = time.perf_counter()
    try:
        stats = run_closed_loop(sim, follower, spec.frames, on_frame, latency_s=latency_s)
    finally:
        follower.close()
        writer.close()
        viz.close()
    wall = time.perf_counter() - t0
    trk = tracking.summary()
    fol = stats.summary()
    metrics = {
        "scenario": {
            "name": SCENARIO,
            "seed": seed,
            "seconds": seconds,
            "odometry": odometry,
            "command_latency_ms": None if latency_s is None else latency_s * 1e3,
        },
        "tracking": trk,
        "following": fol,
        "speed": {
            "fps": spec.frames / wall,
            "latency_ms_p50": fol["latency_ms_p50"],
            "latency_ms_p95": fol["latency_ms_p95"],
        },
    }
    writer.write_metrics(metrics)
    return metrics


def table(m: dict) -> list[tuple[str, str]]:
    t, f, s = m["tracking"], m["following"], m["speed"]

    def num(v, fmt="{:.3f}"):
        return "n/a" if v is None else fmt.format(v)

    return [
        ("TT", num(t["tt"])),
        ("target id changes (ids)", str(t["ids"])),
        ("swaps", str(t["swaps"])),
        ("following error mean / RMS (m)", f"{num(f['following_error_mean_m'])} / {num(f['following_error_rms_m'])}"),
        ("minimum distance to target (m)", num(f["min_distance_target_m"], "{:.2f}")),
        ("minimum distance to anyone (m)", num(f["min_distance_person_m"], "{:.2f}")),
        ("time lost (s)", f"{f['time_lost_s']:.1f}"),
        ("MOTA / IDF1", f"{num(t.get('MOTA'))} / {num(t.get('IDF1'))}"),
        ("frames per second", f"{s['fps']:.1f}"),
        ("latency p50 / p95 (ms)", f"{s['latency_ms_p50']:.1f} / {s['latency_ms_p95']:.1f}"),
        ("commands", ", ".join(f"{k} {v}" for k, v in f["commands"].items())),
    ]
