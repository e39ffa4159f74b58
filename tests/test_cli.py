"""The CLI end to end, as separate processes: info, run, convert round trips, demo, and bad input."""

import csv
import json
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest

from conftest import run_lopf, shared
from lopf.io import open_source
from lopf.io.pcap import write_pcap
from test_pcap import vlp16_packets


@pytest.fixture()
def capture(tmp_path: Path) -> Path:
    path = tmp_path / "in" / "capture.pcap"
    path.parent.mkdir()
    write_pcap(path, [(t, 2368, p) for t, p in vlp16_packets(400)])
    return path


def test_version():
    assert run_lopf("--version").stdout.strip() == f"lopf {version('lopf')}"


def test_info_text_and_json(capture: Path):
    text = run_lopf("info", capture).stdout
    assert "kind: pcap" in text and "sensor: vlp16" in text and "n_frames: 6" in text
    doc = json.loads(run_lopf("info", capture, "--json").stdout)
    assert doc["n_frames"] == len(doc["frames"]) == 6
    assert [f["index"] for f in doc["frames"]] == list(range(6))
    assert all(f["n_points"] > 0 and f["stamp_ns"] >= 10**9 for f in doc["frames"])
    assert doc["return_modes"] == ["strongest"]


def read_csv(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_run_writes_a_new_results_folder_each_time(capture: Path, tmp_path: Path):
    out = tmp_path / "results"
    rrd = tmp_path / "run.rrd"
    run_lopf("run", capture, "--out", out, "--rrd", rrd, "--start", 1, "--n-frames", 3)
    run_lopf("run", capture, "--out", out)
    folders = sorted(out.iterdir())
    assert len(folders) == 2
    for folder in folders:
        assert {p.name for p in folder.iterdir()} >= {
            "config.yaml",
            "frames.csv",
            "detections.csv",
            "tracks.csv",
            "target.csv",
            "commands.csv",
        }
    first = read_csv(folders[0] / "frames.csv")
    assert [r["frame"] for r in first] == ["1", "2", "3"] and all(int(r["n_points"]) > 0 for r in first)
    assert len(read_csv(folders[1] / "frames.csv")) == 6
    assert [r["state"] for r in read_csv(folders[0] / "target.csv")] == ["none"] * 3
    assert (folders[0] / "config.yaml").read_text() == run_lopf("dump-config").stdout
    assert rrd.stat().st_size > 10_000
    proc = run_lopf("run", capture, "--out", out, "--rrd", rrd, check=False)
    assert proc.returncode == 2 and "exists already" in proc.stderr


def test_rrd_opens_in_rerun_with_the_entity_tree(capture: Path, tmp_path: Path):
    rerun = Path(sys.executable).parent / "rerun"
    if not rerun.exists():
        pytest.skip("the rerun CLI is not installed beside this interpreter")
    rrd = tmp_path / "rec.rrd"
    run_lopf("run", capture, "--out", tmp_path / "res", "--rrd", rrd)
    assert subprocess.run([rerun, "rrd", "verify", rrd], capture_output=True).returncode == 0
    listing = subprocess.run([rerun, "rrd", "print", rrd], capture_output=True, text=True).stdout
    assert "/world/lidar/points" in listing and "Points3D:positions" in listing
    assert "/world/lidar - data columns: [Transform3D" in listing and "/world/lidar/clusters" in listing
    assert "/world - data columns: [ViewCoordinates" in listing


def frames_of(path: Path, **kw):
    return list(open_source(path, **kw))


def test_convert_round_trip_pcap_bag1_pcd_mcap_db3(capture: Path, tmp_path: Path):
    original = frames_of(capture)
    bag1, pcd, mcap, db3 = (tmp_path / n for n in ("a.bag", "b_pcd", "c.mcap", "d.db3"))
    run_lopf("convert", capture, bag1)
    run_lopf("convert", bag1, pcd)
    run_lopf("convert", pcd, mcap)
    run_lopf("convert", tmp_path / "c", db3, "--out-topic", "/velodyne_points")
    assert (tmp_path / "c" / "c.mcap").is_file() and (tmp_path / "d" / "d.db3").is_file()
    for path in (bag1, pcd, tmp_path / "c", tmp_path / "d"):
        back = frames_of(path)
        assert [f.stamp_ns for f in back] == [f.stamp_ns for f in original]
        for a, b in zip(original, back, strict=True):
            assert a.points.dtype.names == b.points.dtype.names
            for name in a.points.dtype.names:
                np.testing.assert_array_equal(a.points[name], b.points[name])
    assert sorted(p.name for p in pcd.iterdir())[0] == f"{original[0].stamp_ns:019d}.pcd"
    proc = run_lopf("convert", capture, bag1, check=False)
    assert proc.returncode == 2 and "exists already; lopf never overwrites" in proc.stderr


def test_convert_real_bag_to_pcd(tmp_path: Path):
    bag = shared("nebula-vlp16-ros2bag/vlp16_rosbag2")
    proc = run_lopf("convert", bag, tmp_path / "pcd", "--n-frames", 3)
    assert "wrote 3 frames" in proc.stdout
    assert len(frames_of(tmp_path / "pcd")) == 3


def test_run_with_labels_writes_metrics(tmp_path: Path):
    root = shared("kitti-object-openpcdet-pr653/training")
    run_lopf("run", root / "velodyne", "--labels", root, "--out", tmp_path / "res")
    folder = next((tmp_path / "res").iterdir())
    metrics = json.loads((folder / "metrics.json").read_text())["labels"]
    assert metrics["format"] == "kitti" and metrics["frames_labelled"] == 3 and metrics["persons"] == 2
    assert metrics["person_points_median"] == pytest.approx((377 + 70) / 2)


def test_demo_runs_end_to_end(tmp_path: Path):
    """The closed-loop demo: a results folder with the recording, the scene, the per-frame files and the
    following metrics, and the table printed."""
    proc = run_lopf("demo", "--seconds", 3, "--out", tmp_path)
    folder = next(tmp_path.iterdir())
    assert (folder / "run.rrd").stat().st_size > 10_000 and (folder / "scenario.yaml").is_file()
    assert len(read_csv(folder / "frames.csv")) == 30 and len(read_csv(folder / "commands.csv")) == 30
    assert "open the recording with: rerun" in proc.stdout and "following error mean / RMS" in proc.stdout
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["following"]["frames"] == 30 and metrics["tracking"]["frames"] == 30
    assert metrics["following"]["min_distance_target_m"] > 0.5 and metrics["speed"]["fps"] > 0


@pytest.mark.parametrize(
    "args, needle",
    [
        (["info", "no/such/file.pcap"], "no/such/file.pcap: no such file or folder"),
        (["info", "{tmp}/x.weird"], "cannot tell what kind of recording this is"),
        (["info", "{capture}", "--format", "lidar"], "unknown source format 'lidar'"),
        (["info", "{capture}", "--topic", "/points"], "--topic applies to bags"),
        (["run", "{capture}", "--labels", "{tmp}/nope.jsonl"], "nope.jsonl: no such label file"),
        (["run", "{capture}", "--labels", "{tmp}/bad.jsonl", "--out", "{tmp}/r"], "bad.jsonl: line 1"),
        (["convert", "{capture}", "{tmp}/out.bag", "--config", "{tmp}/bad.yaml"], "bad.yaml: unknown key 'sorce'"),
    ],
)
def test_bad_input_gives_one_clear_line(capture: Path, tmp_path: Path, args: list[str], needle: str):
    (tmp_path / "x.weird").write_text("?")
    (tmp_path / "bad.jsonl").write_text("{not json\n")
    (tmp_path / "bad.yaml").write_text("sorce: {}\n")
    args = [a.format(tmp=tmp_path, capture=capture) for a in args]
    proc = run_lopf(*args, check=False)
    assert proc.returncode == 2, proc.stderr
    assert needle in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_run_detects_people_and_scores_the_detections(tmp_path: Path):
    """A simulated source carries its labels: detections.csv lists the people, metrics.json scores them overall
    and by range band."""
    run_lopf("run", "sim:side-by-side:7", "--n-frames", 8, "--out", tmp_path / "res")
    folder = next((tmp_path / "res").iterdir())
    rows = read_csv(folder / "detections.csv")
    assert len(rows) >= 8 and {"frame", "stamp_ns", "x", "y", "z", "score"} <= set(rows[0])
    assert all(float(r["score"]) > 0.5 for r in rows)
    det = json.loads((folder / "metrics.json").read_text())["detection"]
    assert det["frames"] == 8 and det["recall"] > 0.7 and det["PPV"] > 0.7
    assert set(det["by_range"]) == {"0-5 m", "5-10 m", "10-15 m", "15-25 m"}
    assert {"ACC", "P_LCAS", "e_m", "F1"} <= set(det)


def test_bench_times_every_stage_against_the_authors_settings():
    result = json.loads(run_lopf("bench", "-n", 4, "--json", "--scaling", "none").stdout)
    ours = result["ours"]
    assert set(ours["stages"]) == {"roi", "ground", "outliers", "clusters", "features", "cnn"}
    assert all(v["p50"] >= 0 and v["p95"] >= v["p50"] for v in ours["stages"].values())
    assert ours["total"]["p50"] > 0 and ours["clusters_per_frame"] > 0 and ours["points_per_frame"] > 10_000
    assert result["authors"]["total"]["p50"] > 0 and result["ratio_p50"] > 0
    proc = run_lopf("bench", "-n", 2, "--scaling", "vlp99", check=False)
    assert proc.returncode == 2 and "unknown sensor 'vlp99'" in proc.stderr
