"""`lopf eval`: the scenario suite on fresh seeds, for one or more configurations, as markdown tables — lopf
against its own baselines, as the paper's Tables V, VI and IX: without re-identification, the particle filter
instead of the UKF, without odometry.

Built-in configurations (or give YAML files of overrides; one that leaves `odometry.mode` at `auto` gets `ours`'
KISS-ICP, since the suite withholds the simulator's poses that `auto` would take):
- `ours`: the defaults, with KISS-ICP odometry (no ground-truth poses);
- `no-reid`: the re-identifier off (the position gate alone recaptures);
- `pf`: the particle filter instead of the UKF;
- `no-odometry`: the sensor taken as fixed (people tracked in the moving sensor frame);
- `truth-poses`: the simulator's poses instead of odometry (the reference for odometry's cost).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from lopf.config import LopfConfig, load_config
from lopf.eval.detection import DetectionMetrics
from lopf.eval.tracking import TrackingMetrics
from lopf.io.labels import label_frame
from lopf.pipeline import Follower

BUILT_IN = {
    "ours": {"odometry": {"mode": "kiss_icp"}},
    "no-reid": {"odometry": {"mode": "kiss_icp"}, "reid": {"enabled": False}},
    "pf": {"odometry": {"mode": "kiss_icp"}, "tracking": {"filter": "pf"}},
    "no-odometry": {"odometry": {"mode": "none"}},
    "truth-poses": {"odometry": {"mode": "truth"}},
}


def resolve(name: str, base: Path | None = None) -> LopfConfig:
    if name in BUILT_IN:
        return load_config(base, BUILT_IN[name])
    path = Path(name)
    if path.suffix in (".yaml", ".yml"):
        cfg = load_config(path)
        if cfg.odometry.mode == "auto":  # it takes the source's poses, which run_one removes: a fixed sensor
            cfg = cfg.model_copy(update={"odometry": cfg.odometry.model_copy(update={"mode": "kiss_icp"})})
        return cfg
    from lopf.errors import ConfigError

    raise ConfigError(f"{name!r}: not a built-in configuration ({', '.join(BUILT_IN)}) nor a .yaml file")


def run_one(cfg: LopfConfig, scenario: str, seed: int, frames: int | None = None) -> dict:
    """Metrics of one simulated run of a scenario."""
    from lopf.sim.simulator import Simulation
    from lopf.sim.suite import make_scenario

    sim = Simulation(make_scenario(scenario, seed=seed))
    follower = Follower.from_config(cfg)
    tracking, detection = TrackingMetrics(), DetectionMetrics(max_range_m=cfg.roi.max_range_m)
    n = sim.spec.frames if frames is None else min(frames, sim.spec.frames)
    step_ms, stage_ms = [], {s: [] for s in ("tracking", "target", "odometry")}
    try:
        for i in range(n):
            frame, record = sim.frame(i)
            if cfg.odometry.mode != "truth":
                frame.T_world_sensor = None  # odometry must find the pose itself
            truth = label_frame(record)
            t0 = time.perf_counter()
            r = follower.step(frame)
            step_ms.append((time.perf_counter() - t0) * 1e3)
            for s in stage_ms:
                stage_ms[s].append(r.timings_ms.get(s, 0.0))
            tracking.add(r, truth)
            detection.add(frame.xyz, r.clusters, truth)
    finally:
        follower.close()
    out = {"seed": seed, **tracking.summary()}
    det = detection.summary()
    out.update(
        PPV=det["PPV"],
        ACC=det["ACC"],
        recall=det["recall"],
        P_LCAS=det["P_LCAS"],
        e_m=det["e_m"],
        ms_p50=float(np.median(step_ms)),
        ms_p95=float(np.percentile(step_ms, 95)),
        track_target_ms_p50=float(np.median(np.add(stage_ms["tracking"], stage_ms["target"]))),
        odometry_ms_p50=float(np.median(stage_ms["odometry"])),
        odometry_failures=follower.odometry.failures,
        reid_trainings=follower.reid.trainings if follower.reid else 0,
        reid_train_ms=(float(np.median(follower.reid.train_ms)) if follower.reid and follower.reid.train_ms else None),
    )
    return out


def run_guarded(cfg: LopfConfig, scenario: str, seed: int, frames: int | None = None) -> dict:
    """run_one, or {"seed", "error"} when the run raised: one failed run does not end the others."""
    try:
        return run_one(cfg, scenario, seed, frames)
    except Exception as err:  # reported in eval.md and eval.json, and by the exit status
        return {"seed": seed, "error": f"{type(err).__name__}: {err}"}


def run_all(cfgs: dict, scenarios: list[str], seeds: list[int], frames: int | None = None, jobs: int = 1, log=None):
    """{config: {scenario: [run_one per seed]}}. With jobs > 1 the runs go to that many processes at once; each
    run is deterministic, so only the timings differ from running them one after another (they share cores). A
    run that raised is {"seed", "error"}."""
    plan = [(name, scenario, seed) for name in cfgs for scenario in scenarios for seed in seeds]

    def said(name, scenario, seed, result) -> str:
        return f"{name}: {scenario} seed {seed} " + (f"FAILED: {result['error']}" if "error" in result else "done")

    if jobs <= 1:
        done = []
        for name, scenario, seed in plan:
            done.append(run_guarded(cfgs[name], scenario, seed, frames))
            if log:
                log(said(name, scenario, seed, done[-1]))
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
            futures = [pool.submit(run_guarded, cfgs[name], scenario, seed, frames) for name, scenario, seed in plan]
            done = []
            for (name, scenario, seed), future in zip(plan, futures, strict=True):
                done.append(future.result())
                if log:
                    log(said(name, scenario, seed, done[-1]))
    raw: dict = {name: {scenario: [] for scenario in scenarios} for name in cfgs}
    for (name, scenario, _), result in zip(plan, done, strict=True):
        raw[name][scenario].append(result)
    return raw


COLUMNS = [
    ("tt", "TT", "{:.3f}"),
    ("ids", "IDS", "{}"),
    ("swaps", "swaps", "{}"),
    ("recaptures_correct", "recaptured", "{}"),
    ("recaptures_wrong", "wrong recaptures", "{}"),
    ("MOTA", "MOTA", "{:.3f}"),
    ("IDF1", "IDF1", "{:.3f}"),
    ("PPV", "PPV", "{:.3f}"),
    ("recall", "recall", "{:.3f}"),
    ("target_error_world_rms_m", "target error world (m)", "{:.3f}"),
    ("ms_p50", "ms p50", "{:.1f}"),
]


def aggregate(runs: list[dict]) -> dict:
    """Means of the rates, sums of the counts, over the seeds of one scenario and configuration (runs that failed
    are counted in `failed`, and left out)."""
    failed = sum("error" in r for r in runs)
    runs = [r for r in runs if "error" not in r]
    out: dict = {"failed": failed} if failed else {}
    for key in runs[0] if runs else ():
        if key == "seed":
            continue
        vals = [r[key] for r in runs if r.get(key) is not None]
        if not vals or not isinstance(vals[0], (int, float)):
            continue
        out[key] = (
            int(sum(vals)) if isinstance(vals[0], int) and not isinstance(vals[0], bool) else float(np.mean(vals))
        )
    return out


def seed_cell(run: dict) -> str:
    """One run in a word: its TT, and its swaps, id changes and wrong recaptures where there are any."""
    if "error" in run:
        return "failed"
    text = "n/a" if run.get("tt") is None else f"{run['tt']:.3f}"
    for key, word in (("swaps", "swap"), ("ids", "id change"), ("recaptures_wrong", "wrong recapture")):
        n = run.get(key) or 0
        if n:
            text += f", {n} {word}{'s' if n > 1 else ''}"
    return text


def markdown(results: dict, seeds: list[int], raw: dict | None = None) -> str:
    """results: {config: {scenario: aggregate}}; raw ({config: {scenario: [run per seed]}}), with several seeds:
    a table of TT and mistakes seed by seed as well, since the goals hold for every run, not for the mean."""
    lines = [f"# lopf eval: the scenario suite, seeds {', '.join(map(str, seeds))}", ""]
    for config, by_scenario in results.items():
        lines += [f"## {config}", "", "| scenario | " + " | ".join(c[1] for c in COLUMNS) + " |"]
        lines.append("|---" * (len(COLUMNS) + 1) + "|")
        for scenario, agg in by_scenario.items():
            cells = [fmt.format(agg[k]) if agg.get(k) is not None else "n/a" for k, _, fmt in COLUMNS]
            lines.append(f"| {scenario} | " + " | ".join(cells) + " |")
        lines.append("")
        failed = [(sc, r) for sc, runs in (raw or {}).get(config, {}).items() for r in runs if "error" in r]
        if failed:
            lines += ["Runs that failed (left out of the table above):", ""]
            lines += [f"- {sc} seed {r['seed']}: {r['error']}" for sc, r in failed] + [""]
        if raw is not None and len(seeds) > 1:
            lines += [f"TT by seed ({config}), with the run's swaps, id changes and wrong recaptures:", ""]
            lines += ["| scenario | " + " | ".join(f"seed {s}" for s in seeds) + " |", "|---" * (len(seeds) + 1) + "|"]
            for scenario, runs in raw[config].items():
                lines.append(f"| {scenario} | " + " | ".join(seed_cell(r) for r in runs) + " |")
            lines.append("")
    if len(results) > 1:
        lines += ["## configurations side by side (mean over scenarios)", ""]
        keys = [
            ("tt", "TT"),
            ("ids", "IDS"),
            ("swaps", "swaps"),
            ("recaptures_wrong", "wrong recaptures"),
            ("MOTA", "MOTA"),
            ("IDF1", "IDF1"),
            ("ms_p50", "ms p50"),
        ]
        lines += ["| configuration | " + " | ".join(k[1] for k in keys) + " |", "|---" * (len(keys) + 1) + "|"]
        for config, by_scenario in results.items():
            cells = []
            for k, _ in keys:
                vals = [a[k] for a in by_scenario.values() if a.get(k) is not None]
                cells.append(
                    "n/a"
                    if not vals
                    else (str(int(sum(vals))) if k in ("ids", "swaps", "recaptures_wrong") else f"{np.mean(vals):.3f}")
                )
            lines.append(f"| {config} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)
