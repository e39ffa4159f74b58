"""The `lopf` command line."""

from __future__ import annotations

import functools
import json
import logging
import sys
from pathlib import Path
from typing import Annotated

import typer

from lopf import __version__
from lopf.errors import LopfError

app = typer.Typer(
    name="lopf",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode="rich",
    help="LiDAR-only person following: detect, track and follow one person with a 3D LiDAR.",
)

log = logging.getLogger("lopf")

SourceArg = Annotated[
    Path,
    typer.Argument(
        help="A recording: a folder of .pcd/.ply/.npy/.bin frames, one such "
        "file, a ROS 1 .bag, a ROS 2 bag folder, or a .pcap."
    ),
]
TopicOpt = Annotated[
    str | None,
    typer.Option("--topic", "-t", help="Bag topic (default: the only point-cloud topic).", rich_help_panel="Input"),
]
FormatOpt = Annotated[
    str | None,
    typer.Option(
        "--format",
        "-f",
        help="Source kind when the path does not tell: folder, bag, pcap, pcd, ply, npy, kitti-bin, nuscenes-bin.",
        rich_help_panel="Input",
    ),
]
ConfigOpt = Annotated[
    Path | None, typer.Option("--config", "-c", help="YAML file of config overrides.", rich_help_panel="Input")
]
TargetAtOpt = Annotated[
    str | None,
    typer.Option(
        "--target-at", help="Follow the person nearest X,Y (m, first sensor frame).", rich_help_panel="Target"
    ),
]
TargetIdOpt = Annotated[
    int | None, typer.Option("--target-id", min=1, help="Follow the track with this id.", rich_help_panel="Target")
]
OdometryOpt = Annotated[
    str | None,
    typer.Option("--odometry", help="auto | none | truth | kiss_icp | poses (odometry.mode).", rich_help_panel="Input"),
]


def _overrides(target_at: str | None = None, target_id: int | None = None, odometry: str | None = None) -> dict:
    """Config overrides from command-line options."""
    out: dict = {}
    if target_at is not None and target_id is not None:
        raise typer.BadParameter("give --target-at or --target-id, not both", param_hint="--target-at")
    if target_at is not None:
        try:
            x, y = (float(v) for v in target_at.split(","))
        except ValueError:
            raise typer.BadParameter(
                f"{target_at!r}: expected X,Y in metres, e.g. 2.0,0.5", param_hint="--target-at"
            ) from None
        out["target"] = {"select": "position", "at": [x, y]}
    if target_id is not None:
        out["target"] = {"select": "id", "id": target_id}
    if odometry is not None:
        out["odometry"] = {"mode": odometry}
    return out


def _version(value: bool) -> None:
    if value:
        typer.echo(f"lopf {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Show the version and exit.")
    ] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Log debug messages.")] = False,
) -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_LowerLevelFormatter("lopf: %(levelname)s: %(message)s"))
    logging.basicConfig(level=logging.DEBUG if verbose else logging.WARNING, handlers=[handler], force=True)
    logging.getLogger("lopf").setLevel(logging.DEBUG if verbose else logging.INFO)


class _LowerLevelFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        record.levelname = record.levelname.lower()
        return super().format(record)


def user_errors(fn):
    """Turn a user's mistake into one clear line and exit code 2; Ctrl-C into exit code 130."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except LopfError as err:
            typer.echo(f"lopf: error: {err}", err=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            typer.echo("lopf: interrupted", err=True)
            raise typer.Exit(130) from None

    return wrapper


def _open(source: Path, topic, fmt, config, overrides: dict | None = None):
    from lopf.config import load_config
    from lopf.io import open_source

    cfg = load_config(config, overrides)
    return open_source(source, topic=topic, kind=fmt, config=cfg.source), cfg


def _progress(total: int | None, label: str):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(
        TextColumn(label),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        disable=not sys.stderr.isatty(),
        transient=True,
    )


@app.command()
@user_errors
def info(
    source: SourceArg,
    topic: TopicOpt = None,
    fmt: FormatOpt = None,
    config: ConfigOpt = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print JSON, with every frame's index, stamp and point count.")
    ] = False,
) -> None:
    """What a recording holds: kind, topics, fields, sensor, frames.

    [dim]Example: lopf info capture.pcap --json[/dim]
    """
    src, _ = _open(source, topic, fmt, config)
    with src:
        frames = [{"index": f.index, "stamp_ns": f.stamp_ns, "n_points": len(f)} for f in src]
        desc = src.describe()
        desc.update(n_frames=len(frames), skipped=dict(src.skipped))
    if as_json:
        typer.echo(json.dumps({**desc, "frames": frames}, indent=2, default=str))
        return
    for key, value in desc.items():
        if key == "topics":
            value = ", ".join(f"{t['topic']} ({t['type']})" for t in value)
        typer.echo(f"{key:>14}: {value}")
    if frames:
        n = [f["n_points"] for f in frames]
        span = (frames[-1]["stamp_ns"] - frames[0]["stamp_ns"]) * 1e-9
        typer.echo(f"{'duration':>14}: {span:.3f} s")
        typer.echo(f"{'points/frame':>14}: min {min(n)}, median {sorted(n)[len(n) // 2]}, max {max(n)}")


@app.command("dump-config")
@user_errors
def dump_config_cmd(config: ConfigOpt = None) -> None:
    """Print the configuration (the defaults, or a file's overrides applied) as YAML."""
    from lopf.config import dump_config, load_config

    typer.echo(dump_config(load_config(config)), nl=False)


@app.command()
@user_errors
def run(
    source: SourceArg,
    config: ConfigOpt = None,
    labels: Annotated[
        Path | None,
        typer.Option(
            "--labels",
            "-l",
            help="Ground truth: labels.jsonl, a KITTI folder, OpenPCDet/L-CAS txt folder, nuScenes JSON.",
            rich_help_panel="Input",
        ),
    ] = None,
    label_format: Annotated[
        str | None,
        typer.Option(
            "--label-format", help="lopf, kitti, openpcdet, lcas, nuscenes (default: guessed).", rich_help_panel="Input"
        ),
    ] = None,
    topic: TopicOpt = None,
    fmt: FormatOpt = None,
    out: Annotated[
        Path,
        typer.Option("--out", "-o", help="Folder under which a new results folder is made.", rich_help_panel="Output"),
    ] = Path("results"),
    rrd: Annotated[
        Path | None, typer.Option("--rrd", help="Write a rerun recording to this file.", rich_help_panel="Output")
    ] = None,
    start: Annotated[int, typer.Option("--start", min=0, help="First frame index.")] = 0,
    n_frames: Annotated[int | None, typer.Option("--n-frames", "-n", min=1, help="Number of frames.")] = None,
    target_at: TargetAtOpt = None,
    target_id: TargetIdOpt = None,
    odometry: OdometryOpt = None,
) -> None:
    """Run lopf on a recording and write a new results folder.

    [dim]Example: lopf run recording.bag --topic /velodyne_points --labels labels/ --rrd run.rrd[/dim]
    """
    from lopf.driver import OfflineRun
    from lopf.io.labels import read_labels
    from lopf.io.results import new_results_dir

    src, cfg = _open(source, topic, fmt, config, _overrides(target_at, target_id, odometry))
    with src:
        gt = getattr(src, "ground_truth", None)  # a simulated source knows its own
        if labels is not None:
            gt = read_labels(labels, _frame_names(src), label_format)
        folder = new_results_dir(out, source.stem or "run")
        job = OfflineRun(src, cfg, folder, rrd=rrd, labels=gt, start=start, n_frames=n_frames)
        total = _remaining(src, start, n_frames)
        with _progress(total, "frames") as bar:
            task = bar.add_task("run", total=total)
            summary = job.run(progress=lambda k: bar.advance(task, k))
    _print_summary(summary)


def _frame_names(src) -> list[str]:
    """Names that label files are matched against: file names for folders, else frame indices."""
    files = getattr(src, "files", None)
    return [p.name for p in files] if files else [f"{i:06d}" for i in range(src.n_frames or 0)]


def _remaining(src, start: int, n_frames: int | None) -> int | None:
    n = src.n_frames if src.kind in ("folder", "bag") else None
    if n is None:
        return n_frames
    n = max(n - start, 0)
    return n if n_frames is None else min(n, n_frames)


def _print_summary(summary) -> None:
    for name, value in summary.table():
        typer.echo(f"{name:>28}: {value}")
    labels = summary.metrics.get("labels")
    if labels:
        typer.echo(
            f"{'labelled frames':>28}: {labels['frames_labelled']} of {labels['frames_in_run']}, "
            f"{labels['persons']} person boxes"
        )
    typer.echo(f"results: {summary.folder}")
    if summary.rrd is not None:
        typer.echo(f"recording: {summary.rrd}  (open it with: rerun {summary.rrd})")


@app.command()
@user_errors
def convert(
    source: SourceArg,
    out: Annotated[
        Path,
        typer.Argument(
            help="OUT.bag: ROS 1 bag; OUT.db3 / OUT.mcap: ROS 2 bag folder OUT; anything else: a folder of PCD files."
        ),
    ],
    topic: TopicOpt = None,
    fmt: FormatOpt = None,
    config: ConfigOpt = None,
    out_topic: Annotated[str, typer.Option("--out-topic", help="Topic of the written bag.")] = "/points",
    start: Annotated[int, typer.Option("--start", min=0, help="First frame index.")] = 0,
    n_frames: Annotated[int | None, typer.Option("--n-frames", "-n", min=1, help="Number of frames.")] = None,
) -> None:
    """Convert a recording to a PCD folder or a ROS 1 / ROS 2 bag of PointCloud2.

    [dim]Example: lopf convert capture.pcap capture.mcap[/dim]
    """
    from lopf.io.writers import write_frames

    src, _ = _open(source, topic, fmt, config)
    with src:
        stop = None if n_frames is None else start + n_frames
        n = write_frames(src.frames(start, stop), out, topic=out_topic)
    typer.echo(f"wrote {n} frames to {out}")
    for reason, count in src.skipped.items():
        typer.echo(f"skipped: {count} {reason}")


@app.command()
@user_errors
def simulate(
    scenario: Annotated[
        str | None, typer.Argument(help="A scenario of the suite (see --list), or a scenario YAML file to replay.")
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="New (or empty) folder to write.")] = None,
    seed: Annotated[int, typer.Option("--seed", "-s", help="Seed of the scenario (an integer).")] = 0,
    frames: Annotated[
        int | None, typer.Option("--frames", "-n", min=1, help="Number of frames (default: the scenario's).")
    ] = None,
    sensor: Annotated[
        str, typer.Option("--sensor", help="vlp16, puck-hires, vlp32c, hdl32e, hdl64e, os1-64.")
    ] = "vlp16",
    rate: Annotated[float, typer.Option("--rate", min=5.0, max=20.0, help="Spin rate in Hz.")] = 10.0,
    mount_height: Annotated[
        float | None, typer.Option("--mount-height", min=0.2, max=3.0, help="Sensor height above the ground, m.")
    ] = None,
    tilt: Annotated[
        float | None, typer.Option("--tilt", min=-20.0, max=20.0, help="Sensor pitch, degrees (positive looks down).")
    ] = None,
    fmt: Annotated[str, typer.Option("--format", "-f", help="pcd, bag1, bag2 or pcap.")] = "pcd",
    list_: Annotated[bool, typer.Option("--list", help="List the scenarios and exit.")] = False,
) -> None:
    """Simulate a scenario: a spinning LiDAR's frames with exact labels (labels.jsonl, scenario.yaml).

    [dim]Example: lopf simulate crossing --seed 3 --out data/crossing-3 --format bag2[/dim]
    """
    from lopf.sensors import get_sensor
    from lopf.sim.record import record
    from lopf.sim.scenario import load_scenario
    from lopf.sim.suite import SUITE, make_scenario

    if list_:
        for name, entry in SUITE.items():
            typer.echo(f"{name:16} {entry.frames:5d} frames  {entry.description}")
        return
    if scenario is None or out is None:
        raise LopfError("name a scenario (lopf simulate --list) and an output folder (--out)")
    get_sensor(sensor)
    if scenario.endswith((".yaml", ".yml")):
        spec = load_scenario(Path(scenario))
        if frames:
            spec.frames = frames
    else:
        spec = make_scenario(scenario, seed, frames, sensor, rate, mount_height, tilt)
    with _progress(spec.frames, spec.name) as bar:
        task = bar.add_task("sim", total=spec.frames)
        path = record(spec, out, fmt, progress=lambda k: bar.advance(task, k))
    typer.echo(f"wrote {spec.frames} frames of {spec.name} (seed {spec.seed}) to {path}")
    typer.echo(f"labels: {out / 'labels.jsonl'}  scenario: {out / 'scenario.yaml'}")


@app.command()
@user_errors
def bench(
    source: Annotated[
        Path | None, typer.Argument(help="Frames to time (default: a simulated VLP-16 sequence).")
    ] = None,
    topic: TopicOpt = None,
    fmt: FormatOpt = None,
    config: ConfigOpt = None,
    frames: Annotated[int, typer.Option("--frames", "-n", min=2, help="Frames to time.")] = 50,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
    no_baseline: Annotated[bool, typer.Option("--no-baseline", help="Skip the authors' settings.")] = False,
    scaling: Annotated[
        str, typer.Option("--scaling", help="Simulated sensors for the cost against points ('none': skip).")
    ] = "vlp16,vlp32c,hdl64e",
) -> None:
    """Time detection per stage on one core, against the authors' settings, for VLP-16, VLP-32C, HDL-64E.

    [dim]Example: lopf bench --json > bench.json[/dim]
    """
    import os

    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")  # one core (before numpy's BLAS and open3d start their threads)
    from lopf.bench import bench as run_bench
    from lopf.bench import table
    from lopf.config import load_config

    cfg = load_config(config)
    given = None
    if source is not None:
        src, cfg = _open(source, topic, fmt, config)
        with src:
            given = list(src.frames(0, frames))
    result = run_bench(
        cfg,
        given,
        frames,
        baseline=not no_baseline,
        sensors=_sensor_list(scaling),
        log=(lambda *_: None) if as_json else (lambda m: typer.echo(m, err=True)),
    )
    typer.echo(json.dumps(result, indent=2) if as_json else "\n".join(table(result)))


def _sensor_list(text: str) -> tuple[str, ...]:
    from lopf.sensors import SENSORS

    names = tuple(n.strip() for n in text.split(",") if n.strip() and n.strip() != "none")
    unknown = [n for n in names if n not in SENSORS]
    if unknown:
        raise typer.BadParameter(f"unknown sensor {unknown[0]!r}; known: {', '.join(SENSORS)}", param_hint="--scaling")
    return names


@app.command(name="eval")
@user_errors
def eval_suite(
    configs: Annotated[
        list[str] | None,
        typer.Argument(help="Configurations: ours, no-reid, pf, no-odometry, truth-poses, or YAML files."),
    ] = None,
    scenarios: Annotated[
        str, typer.Option("--scenarios", "-s", help="Comma-separated scenario names, or 'all'.")
    ] = "all",
    seeds: Annotated[str, typer.Option("--seeds", help="Comma-separated seeds (fresh ones: not 0-5).")] = "1000,1001",
    frames: Annotated[int | None, typer.Option("--frames", "-n", min=2, help="At most this many frames a run.")] = None,
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder under which the results folder is made.")] = Path(
        "results"
    ),
    jobs: Annotated[
        int,
        typer.Option(
            "--jobs",
            "-j",
            min=1,
            max=64,
            help="Runs at once, each in its own process (its ms figures then share cores).",
        ),
    ] = 1,
) -> None:
    """Run the simulated scenario suite for one or more configurations; write eval.md and eval.json.

    [dim]Example: lopf eval ours no-reid pf no-odometry --seeds 1000,1001,1002[/dim]
    """
    from lopf.eval.suite import aggregate, markdown, resolve, run_all
    from lopf.io.results import new_results_dir
    from lopf.sim.suite import SUITE

    names = configs or ["ours"]
    cfgs = {n: resolve(n) for n in names}
    chosen = list(SUITE) if scenarios == "all" else [s.strip() for s in scenarios.split(",") if s.strip()]
    unknown = [s for s in chosen if s not in SUITE]
    if unknown:
        raise typer.BadParameter(f"unknown scenario {unknown[0]!r}; see lopf simulate --list", param_hint="--scenarios")
    try:
        seed_list = [int(v) for v in seeds.split(",") if v.strip()]
    except ValueError:
        raise typer.BadParameter(f"{seeds!r}: expected integers separated by commas", param_hint="--seeds") from None
    folder = new_results_dir(out, "eval")
    raw = run_all(cfgs, chosen, seed_list, frames, jobs, log=lambda m: typer.echo(m, err=True))
    results = {name: {sc: aggregate(runs) for sc, runs in by_scenario.items()} for name, by_scenario in raw.items()}
    text = markdown(results, seed_list, raw)
    (folder / "eval.md").write_text(text)
    (folder / "eval.json").write_text(
        json.dumps({"seeds": seed_list, "runs": raw, "aggregate": results}, indent=2) + "\n"
    )
    typer.echo(text)
    typer.echo(f"results: {folder}")
    failed = [(n, sc, r) for n, by in raw.items() for sc, runs in by.items() for r in runs if "error" in r]
    if failed:
        for n, sc, r in failed:
            typer.echo(f"error: {n}: {sc} seed {r['seed']} failed: {r['error']}", err=True)
        raise typer.Exit(1)


@app.command()
@user_errors
def live(
    bind: Annotated[str, typer.Option("--bind", help="Address to receive on.")] = "0.0.0.0",
    port: Annotated[int, typer.Option("--port", min=1, max=65535, help="UDP port of the data packets.")] = 2368,
    position_port: Annotated[
        int, typer.Option("--position-port", min=0, max=65535, help="UDP port of position packets (0: none).")
    ] = 8308,
    sensor: Annotated[str | None, typer.Option("--sensor", help="Sensor model (source.sensor), e.g. vlp16.")] = None,
    cmd_udp: Annotated[
        str, typer.Option("--cmd-udp", help="Where each command goes, as one JSON datagram (HOST:PORT).")
    ] = "127.0.0.1:9000",
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder under which the results folder is made.")] = Path(
        "results"
    ),
    rrd: Annotated[Path | None, typer.Option("--rrd", help="Write a rerun recording to this file.")] = None,
    duration: Annotated[float | None, typer.Option("--duration", min=0.1, help="Stop after this many seconds.")] = None,
    config: ConfigOpt = None,
    target_at: TargetAtOpt = None,
    target_id: TargetIdOpt = None,
    odometry: OdometryOpt = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No status line.")] = False,
) -> None:
    """Follow a person live from a Velodyne's UDP stream; send motion commands as JSON datagrams.

    [dim]Example: lopf live --cmd-udp 127.0.0.1:9000 --rrd live.rrd --duration 60[/dim]
    """
    from lopf.config import load_config
    from lopf.io.results import new_results_dir
    from lopf.live import LiveOptions, LiveRun, parse_host_port
    from lopf.sensors import get_sensor

    over = _overrides(target_at, target_id, odometry)
    if sensor is not None:
        over.setdefault("source", {})["sensor"] = sensor
    cfg = load_config(config, over)
    sens = get_sensor(cfg.source.sensor, packets=True)
    cmd = parse_host_port(cmd_udp, "--cmd-udp")
    if rrd is not None and rrd.exists():
        raise typer.BadParameter(f"{rrd} exists already; lopf never overwrites", param_hint="--rrd")
    opts = LiveOptions(bind, port, position_port or None, cmd, duration, status=not quiet)
    folder = new_results_dir(out, "live")
    typer.echo(f"receiving {sens.name} packets on {bind}:{port}; commands to {cmd[0]}:{cmd[1]}; Ctrl-C ends", err=True)
    summary = LiveRun(cfg, sens, opts, folder, rrd).run()
    lv = summary["live"]
    for name, value in [
        ("rotations processed", f"{lv['processed_rotations']} of {lv['rotations']}"),
        ("dropped rotations", str(lv["dropped_rotations"])),
        ("lost packets", str(lv["lost_packets"])),
        ("ignored datagrams", str(sum(lv["ignored_datagrams"].values()))),
        ("latency p50 / p95 (ms)", _p50_p95_text(lv["latency_ms_p50"], lv["latency_ms_p95"])),
        ("commands sent", str(lv["commands_sent"])),
        *[(f"issue: {k}", str(v)) for k, v in summary["issues"].items()],
    ]:
        typer.echo(f"{name:>28}: {value}")
    typer.echo(f"{'results':>28}: {folder}")


def _p50_p95_text(p50: float | None, p95: float | None) -> str:
    return "n/a" if p50 is None else f"{p50:.1f} / {p95:.1f}"


@app.command()
@user_errors
def replay(
    source: Annotated[str, typer.Argument(help="A .pcap/.pcapng capture, or sim:NAME[:SEED].")],
    to: Annotated[str, typer.Option("--to", help="Where the data packets go (HOST:PORT).")] = "127.0.0.1:2368",
    rate: Annotated[float, typer.Option("--rate", min=0.01, help="Speed of the replay (2: twice as fast).")] = 1.0,
    loop: Annotated[bool, typer.Option("--loop", help="Start again at the end, until Ctrl-C.")] = False,
) -> None:
    """Send a capture's data and position packets over UDP with their original timing.

    [dim]Example: lopf replay capture.pcap --to 127.0.0.1:2368 --rate 2[/dim]
    """
    from lopf.replay import replay_source

    stats = replay_source(source, to=to, rate=rate, loop=loop)
    typer.echo(f"sent {stats.data} data and {stats.position} position packets ({stats.passes} pass(es))")


@app.command()
@user_errors
def demo(
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Folder under which the demo's results folder is made.")
    ] = Path("results"),
    seconds: Annotated[float, typer.Option("--seconds", min=1.0, max=600.0, help="Length of the scene.")] = 40.0,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the scene.")] = 0,
    latency_ms: Annotated[
        float,
        typer.Option(
            "--latency",
            min=0.0,
            max=1000.0,
            help="From the end of a sweep to its command acting on the robot; fixed, so that a run repeats.",
        ),
    ] = 50.0,
) -> None:
    """Run lopf end to end in the closed loop: a simulated robot with a VLP-16, driven by lopf's commands,
    follows one of three people through a furnished room.
    """
    from lopf.following.demo import run_demo, table
    from lopf.io.results import new_results_dir

    folder = new_results_dir(out, "demo")
    n = int(round(seconds * 10))
    typer.echo(f"following one of three people for {seconds:g} s in a simulated furnished room (closed loop) ...")
    with _progress(n, "frames") as bar:
        task = bar.add_task("demo", total=n)
        metrics = run_demo(folder, seconds, seed, latency_s=latency_ms / 1e3, progress=lambda k: bar.advance(task, k))
    for name, value in table(metrics):
        typer.echo(f"{name:>32}: {value}")
    typer.echo(f"{'results':>32}: {folder}")
    typer.echo(f"{'open the recording with':>32}: rerun {folder / 'run.rrd'}")
