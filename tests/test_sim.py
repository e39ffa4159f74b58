"""The simulator against physics, the real VLP-16 reference table, the real pedestrian clusters, and itself."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import run_lopf, shared
from lopf.io import open_source
from lopf.io.labels import LabelBox, read_labels
from lopf.sensors import get_sensor
from lopf.sim.layout import random_body
from lopf.sim.scenario import PersonSpec, RobotSpec, ScenarioSpec, load_scenario
from lopf.sim.simulator import Simulation
from lopf.sim.suite import SUITE, make_scenario

# DESIGN.md §5: points on one person and visible height, real VLP-16 about 0.9 m high, 10 Hz
REFERENCE = {
    (0.8, 1.5): (1345, 0.76),
    (1.5, 2.0): (910, 0.99),
    (2.0, 3.0): (648, 1.23),
    (3.0, 4.5): (422, 1.67),
    (4.5, 7.0): (165, 1.6),
}


def one_person(
    d: float,
    bearing: float,
    heading: float,
    walking: bool,
    seed: int,
    sensor="vlp16",
    mount=0.9,
    rate=10.0,
    height=None,
) -> ScenarioSpec:
    rng = np.random.default_rng(seed)
    x, y = d * np.cos(bearing), d * np.sin(bearing)
    body = random_body(rng) | {"carry": "none"}
    if height:
        body["height_m"] = height
    path = [(x, y), (x + 3 * np.cos(heading), y + 3 * np.sin(heading))] if walking else [(x, y)]
    person = PersonSpec(id=1, path=path, speeds=[1.2] if walking else [], pauses=[0.0] * len(path), **body)
    return ScenarioSpec(
        name="probe",
        seed=seed,
        sensor=sensor,
        rate_hz=rate,
        frames=1,
        extent=(-30, 30, -30, 30),
        people=[person],
        robot=RobotSpec(mount_height_m=mount),
        target_id=1,
    )


def test_person_points_and_visible_height_match_the_real_vlp16_table():
    rng = np.random.default_rng(11)
    for (lo, hi), (ref_points, ref_height) in REFERENCE.items():
        n, height = [], []
        for k in range(16):
            spec = one_person(
                rng.uniform(lo, hi), rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi, np.pi), walking=k % 2 == 0, seed=k
            )
            frame, _ = Simulation(spec).frame(0)
            z = frame.points["z"][frame.points["instance"] == 1]
            n.append(len(z))
            height.append(np.percentile(z, 99) - np.percentile(z, 1))
        # close range (where a follower's target is) within 20%; farther out within the shapes' spread
        tolerance = 0.2 if hi <= 2.0 else 0.4
        assert abs(np.median(n) / ref_points - 1) < tolerance, (lo, hi, np.median(n), ref_points)
        assert abs(np.median(height) - ref_height) < 0.2, (lo, hi, np.median(height), ref_height)


def test_real_kitti_pedestrians_scaled_to_their_sensor():
    """The two KITTI pedestrians (HDL-64E 1.73 m up): our people at their distance and height, same sensor."""
    root = shared("kitti-object-openpcdet-pr653/training")
    src = open_source(root / "velodyne")
    labels = read_labels(root, [p.name for p in src.files])
    for frame in src:
        for box in labels.get(frame.index).objects:
            if not box.is_person:
                continue
            real = int(box.contains(frame.xyz).sum())
            d = float(np.hypot(*box.center_m[:2]))
            sims = []
            for seed in range(8):
                spec = one_person(
                    d,
                    float(np.arctan2(box.center_m[1], box.center_m[0])),
                    seed * 0.8,
                    seed % 2 == 0,
                    seed,
                    sensor="hdl64e",
                    mount=1.73,
                    height=float(box.size_m[2]),
                )
                f, _ = Simulation(spec).frame(0)
                sims.append(int((f.points["instance"] == 1).sum()))
            assert 0.5 < np.median(sims) / real < 1.6, (d, real, sims)


def test_real_nuscenes_pedestrians_scaled_to_their_sensor():
    """nuScenes' pedestrians at 13-18 m (HDL-32E, 20 Hz, about 1.84 m up) are sparse; ours are as sparse."""
    folder = shared("nuscenes-mini-frame-mmdet3d")
    src = open_source(folder)
    frame = next(iter(src))
    labels = read_labels(folder / "annotations_lidar_frame.json", [p.name for p in src.files])
    real, sim = [], []
    for k, box in enumerate(b for b in labels.get(0).objects if b.is_person and 13 < np.hypot(*b.center_m[:2]) < 18):
        real.append(int(box.contains(frame.xyz).sum()))
        spec = one_person(
            float(np.hypot(*box.center_m[:2])),
            float(np.arctan2(box.center_m[1], box.center_m[0])),
            k * 0.7,
            k % 2 == 0,
            k,
            sensor="hdl32e",
            mount=1.84,
            rate=20.0,
            height=float(box.size_m[2]),
        )
        f, _ = Simulation(spec).frame(0)
        sim.append(int((f.points["instance"] == 1).sum()))
    assert len(real) >= 6
    assert 0.5 < np.median(sim) / np.median(real) < 2.0, (real, sim)  # some real ones are partly hidden


def test_close_partial_views_are_what_a_follower_sees():
    """Trailing the target, the robot sees it at 1-2 m most of the time, and then only a 0.5-1.1 m slice."""
    for name in ("room-single", "cluttered-3", "campus-follow"):
        sim = Simulation(make_scenario(name, seed=5, frames=300))
        close, heights = 0, []
        frames = range(0, 300, 15)
        for i in frames:
            frame, label = sim.frame(i)
            target = next(o for o in label["objects"] if o["target"])
            d = np.hypot(*target["center"][:2])
            if 1.0 <= d <= 2.0 and target["num_points"] > 50:
                close += 1
                z = frame.points["z"][frame.points["instance"] == 1]
                heights.append(np.percentile(z, 99) - np.percentile(z, 1))
        assert close >= 0.6 * len(frames), name
        assert 0.5 < np.median(heights) < 1.1, name


@pytest.mark.parametrize("name", list(SUITE))
def test_every_scenario_starts_as_a_following_task(name: str):
    """At the start the target is the nearest person, in front of the robot, within 3 m, and seen."""
    spec = make_scenario(name, seed=21, frames=1)
    _, label = Simulation(spec).frame(0)
    people = [o for o in label["objects"] if o["class"] == "person"]
    target = next(o for o in people if o["target"])
    d = {o["id"]: np.hypot(*o["center"][:2]) for o in people}
    assert d[target["id"]] < 3.0 and d[target["id"]] == min(d.values())
    assert abs(np.arctan2(target["center"][1], target["center"][0])) < np.radians(40)
    assert target["num_points"] > 100
    assert len(people) == len(spec.people) and sum(o["target"] for o in people) == 1


def test_every_seed_builds():
    """Fresh seeds are how lopf is judged: the crowded rooms build for seeds 0-69, among them ones whose first
    furnishing leaves the target no lap (the room is furnished again), and `standing` too."""
    for name in ("cluttered-3", "cluttered-4"):
        for seed in range(70):
            spec = make_scenario(name, seed=seed, frames=1)
            assert spec.people and spec.frames == 1, (name, seed)
    # seeds whose first furnishing of the room left no lap, as found: `standing` 8006, 1546, 4248 and 4472
    for seed in (8006, 1546, 4248, 4472):
        assert make_scenario("standing", seed=seed, frames=1).people


def test_crossers_do_not_start_inside_each_other():
    """Crossers wait at their start until they set off: two on the same side never stand in one place (seeds
    2001, 2002 and 2009 once put two bodies 0.02 m apart)."""
    for seed in range(100):
        starts = [p.path[0] for p in make_scenario("crossing", seed=seed, frames=1).people[1:]]
        for i in range(len(starts)):
            for j in range(i + 1, len(starts)):
                assert np.hypot(starts[i][0] - starts[j][0], starts[i][1] - starts[j][1]) >= 0.5, (seed, starts)


def _pair_distances(xy: np.ndarray) -> np.ndarray:
    """(pairs, T) distances between the centres of people at xy (N, T, 2)."""
    n = len(xy)
    return np.array([np.hypot(*(xy[i] - xy[j]).T) for i in range(n) for j in range(i + 1, n)])


@pytest.mark.parametrize("name", ["cluttered-3", "cluttered-4", "crossing", "crowd"])
def test_people_step_aside_rather_than_walk_through_each_other(name: str):
    """With `keep_apart_m` (default 0.5 m) no two people's centres come closer than that (their paths alone bring
    them within 0.02-0.45 m): each steps aside smoothly, by 0.3 m at most, and walks its path where nobody is near;
    with 0 they walk their paths exactly, as before."""
    from lopf.sim.scenario import build, walk_path

    closest_before = []
    for seed in (3000, 4001):
        spec = make_scenario(name, seed=seed)
        t = np.arange(0.0, spec.frames / spec.rate_hz, 0.05)
        spec.keep_apart_m = 0.0
        free = np.stack([p.path.state(t)[0] for p in build(spec)[0].people])
        assert np.array_equal(free, np.stack([walk_path(p).state(t)[0] for p in spec.people]))
        spec.keep_apart_m = 0.5
        people = build(spec)[0].people
        kept = np.stack([p.path.state(t)[0] for p in people])
        n = len(people)
        closest_before.append(_pair_distances(free).min())
        assert _pair_distances(kept).min() >= 0.48, (name, seed)
        step = np.hypot(*(kept - free).transpose(2, 0, 1))
        assert step.max() <= 0.3 + 1e-9, (name, seed)
        sidestep_speed = np.hypot(*np.gradient(kept - free, t, axis=1).transpose(2, 0, 1))
        assert sidestep_speed.max() < 1.5, (name, seed)  # a step aside, not a jump
        far = (np.stack([np.hypot(*(free[i] - free[j]).T) for j in range(n) if j != i]).min(0) > 2.5 for i in range(n))
        for i, f in enumerate(far):
            assert step[i, f].max() < 0.01, (name, seed, i)  # where nobody is near, the path as written
    assert min(closest_before) < 0.45, closest_before  # the paths alone do bring two people too close


GIVE_WAY_M = ScenarioSpec.model_fields["give_way_m"].default  # the scenario default


def _passer(give_way_m: float = GIVE_WAY_M, walls=()) -> ScenarioSpec:
    """A static sensor at the origin; person 1 walks from 4 m ahead to 4 m behind, 0.1 m left of it."""
    from lopf.sim.scenario import WallSpec

    walker = PersonSpec(id=1, path=[(4.0, 0.1), (-4.0, 0.1)], speeds=[1.2], pauses=[0.0, 0.0])
    return ScenarioSpec(
        name="passer",
        frames=70,
        extent=(-10, 10, -10, 10),
        people=[walker],
        walls=[WallSpec(start=a, end=b) for a, b in walls],
        target_id=1,
        give_way_m=give_way_m,
    )


def _centres(sim: Simulation, frames) -> np.ndarray:
    """(frames, 2) person 1's box centre in the sensor frame, from the labels."""
    return np.array([next(o for o in sim.frame(i)[1]["objects"] if o["id"] == 1)["center"][:2] for i in frames])


def test_people_step_aside_for_the_robot_on_the_free_side():
    """A walker whose way runs through the robot passes it `give_way_m` (the scenario default) from its centre, easing
    aside and back (no jump), on the side they walk on; with a wall on that side, on the other; with 0, straight
    through. The labels (what a run is measured against) say where the body was."""
    R, frames = GIVE_WAY_M, range(0, 70, 2)
    straight = _centres(Simulation(_passer(0.0)), frames)
    assert np.hypot(*straight.T).min() < 0.2  # the path runs through the robot
    free = _centres(Simulation(_passer()), frames)
    assert np.hypot(*free.T).min() > R - 0.1
    assert free[np.argmin(np.abs(free[:, 0])), 1] > R - 0.2  # passed on its own (left) side
    assert np.abs(np.diff(free[:, 1])).max() < 0.25  # eased over 0.2 s steps, not a jump
    far = np.abs(straight[:, 0]) > 3.8
    assert np.abs(free[far, 1] - straight[far, 1]).max() < 0.05  # far from the robot, its own path
    walled = _centres(Simulation(_passer(walls=[((-2.0, R), (2.0, R))])), frames)
    assert np.hypot(*walled.T).min() > R - 0.1
    assert walled[np.argmin(np.abs(walled[:, 0])), 1] < 0.2 - R  # the wall blocks the left: passes on the right


def test_people_step_out_of_a_driven_robots_way():
    """The closed loop's robot is not known in advance: a person standing in its way steps aside as it comes
    (judged from where it has been, never from where it will be) and keeps the clearance while it drives past,
    and a run made twice comes out the same."""
    from lopf.following.closed_loop import closed_loop_sim
    from lopf.types import Command, CommandReason

    def run():
        spec = _passer()
        spec.people[0].path, spec.people[0].speeds, spec.people[0].pauses = [(2.5, 0.0)], [], [0.0]
        sim = closed_loop_sim(spec)
        sim.robot.drive(Command(0, 0.6, 0.0, CommandReason.FOLLOWING), 0.0)
        return np.array([np.hypot(*c) for c in _centres(sim, range(0, 70, 5))])

    ahead = run()
    assert ahead[0] > 2.3 and ahead.min() > GIVE_WAY_M - 0.1  # the robot drove 4 m on, through where they stood
    np.testing.assert_array_equal(ahead, run())


@pytest.mark.parametrize("name", ["cluttered-4", "side-by-side", "campus-follow", "crossing"])
def test_labels_agree_with_the_points(name: str):
    """Every point of a person or a compact thing lies in that object's box, and num_points counts them."""
    sim = Simulation(make_scenario(name, seed=3, frames=40))
    for i in (0, 17, 39):
        frame, label = sim.frame(i)
        inst = frame.points["instance"]
        for o in label["objects"]:
            mine = inst == o["id"]
            assert o["num_points"] == int(mine.sum())
            if mine.sum() == 0 or (o["class"] != "person" and max(o["size"]) > 3.0):
                continue  # long walls are scanned over the whole sweep, from a moving robot
            box = LabelBox(np.array(o["center"]), np.array(o["size"]), o["yaw"], o["class"])
            inside = box.contains(frame.xyz[mine]).mean()
            # a thing scanned across two sweep chunks while the robot turns is seen from two poses; one at the
            # sweep's seam is scanned at its start and at its end, 0.1 s apart (cluttered-4 seed 3 frame 17: a box
            # 4.2 m ahead while the robot drives at 0.9 m/s and turns at 0.3 rad/s, 0.13 m apart, 0.875 inside)
            t = frame.points["t"][mine]
            seam = np.ptp(t) > 0.09
            want = 0.995 if o["class"] == "person" else (0.85 if seam else 0.95)
            assert inside >= want, (name, i, o["class"], inside)


def target_points(name: str, frames, seed=2) -> dict[int, int]:
    sim = Simulation(make_scenario(name, seed=seed))
    out = {}
    for i in frames:
        _, label = sim.frame(i)
        out[i] = next(o for o in label["objects"] if o["target"])["num_points"]
    return out


def runs_of_zero(counts: dict[int, int]) -> list[int]:
    """Lengths (in frames) of the runs where the target gets no points."""
    runs, current = [], 0
    for i in sorted(counts):
        if counts[i] == 0:
            current += 1
        elif current:
            runs.append(current)
            current = 0
    return runs + ([current] if current else [])


def test_occlusion_hides_the_target_fully_for_one_to_three_seconds():
    counts = target_points("occlusion", range(0, 200))
    hidden = runs_of_zero(counts)
    assert len(hidden) == 1 and 10 <= hidden[0] <= 30, hidden
    assert counts[0] > 300 and counts[199] > 100  # seen before and after


def test_leave_reenter_target_is_out_of_view_five_seconds_and_returns():
    counts = target_points("leave-reenter", range(0, 400, 2))
    hidden = [2 * r for r in runs_of_zero(counts)]
    assert max(hidden) >= 50, hidden
    assert counts[398] > 100


def test_ground_rings_follow_the_beam_geometry(tmp_path: Path):
    sensor = get_sensor("vlp16")
    for mount in (0.5, 0.9):
        spec = make_scenario("corridor-range", seed=1, frames=1, mount_height_m=mount)
        frame, _ = Simulation(spec).frame(0)
        ground = frame.points[frame.points["class"] == 0]
        rings = sensor.ring_of_laser()
        for laser, elev in enumerate(sensor.elevations_deg):
            if elev >= 0:
                continue
            r = ground[ground["ring"] == rings[laser]]
            expect = mount / np.tan(np.radians(-elev))
            if expect > 8:  # farther, the corridor's walls leave too little floor in view
                continue
            assert len(r) > 40
            assert np.median(np.hypot(r["x"], r["y"])) == pytest.approx(expect, rel=0.03), (mount, elev)
        assert len(frame) > 20_000 and set(np.unique(frame.points["ring"])) == set(range(16))


@pytest.mark.parametrize(
    "sensor, rings, lo, hi",
    [
        ("vlp32c", 32, 30_000, 60_000),
        ("hdl64e", 64, 60_000, 133_500),
        ("os1-64", 64, 30_000, 65_600),
        ("hdl32e", 32, 30_000, 70_000),
    ],
)
def test_sensor_presets(sensor, rings, lo, hi):
    frame, _ = Simulation(make_scenario("cluttered-3", seed=1, frames=1, sensor=sensor)).frame(0)
    assert len(np.unique(frame.points["ring"])) == rings
    assert lo < len(frame) < hi
    assert 0.099 < frame.points["t"].max() <= 0.1002  # one turn


def test_vibration_shakes_the_sensor():
    sim = Simulation(make_scenario("vibration", seed=1, frames=30))
    rolls = []
    for t in np.linspace(0, 2, 40):
        T = sim.robot.T_world_sensor(t)
        rolls.append(np.degrees(np.arctan2(T[2, 1], T[2, 2])))
    spec_roll = sim.spec.robot.vibration.roll_deg
    assert np.ptp(rolls) > spec_roll  # the gait rolls the body both ways on top of the ground's slope


def test_intensity_follows_reflectivity():
    points = np.concatenate(
        [Simulation(make_scenario("campus-follow", seed=s, frames=1)).frame(0)[0].points for s in (4, 5, 6)]
    )
    cls = points["class"]
    signs = points["intensity"][cls == 12]  # retroreflective sign plates on their posts
    assert len(signs) and signs.max() > 120 and np.median(points["intensity"][cls == 0]) < 40


def digest(folder: Path) -> dict[str, str]:
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.mark.parametrize("fmt", ["pcd", "bag1"])
def test_same_seed_same_bytes(tmp_path: Path, fmt: str):
    for k, seed in ((1, 4), (2, 4), (3, 5)):
        run_lopf("simulate", "crossing", "--seed", seed, "--frames", 3, "--format", fmt, "--out", tmp_path / str(k))
    assert digest(tmp_path / "1") == digest(tmp_path / "2")
    assert digest(tmp_path / "1") != digest(tmp_path / "3")


def test_simulated_output_reads_like_any_recording(tmp_path: Path):
    out = tmp_path / "sim"
    proc = run_lopf("simulate", "side-by-side", "--seed", 2, "--frames", 4, "--out", out)
    assert "wrote 4 frames" in proc.stdout
    frames = list(open_source(out))
    assert len(frames) == 4
    assert set(frames[0].points.dtype.names) == {"x", "y", "z", "intensity", "ring", "t", "instance", "class"}
    labels = read_labels(out / "labels.jsonl", [f"{i:06d}" for i in range(4)])
    assert all(sum(b.is_person for b in labels.get(i).objects) == 2 for i in range(4))
    run_lopf("run", out, "--labels", out / "labels.jsonl", "--out", tmp_path / "res")
    metrics = json.loads(next((tmp_path / "res").iterdir()).joinpath("metrics.json").read_text())["labels"]
    assert metrics["persons"] == 8 and metrics["persons_without_points"] == 0
    # the scenario file replays the same frames
    spec = load_scenario(out / "scenario.yaml")
    assert spec == make_scenario("side-by-side", seed=2, frames=4)
    run_lopf("simulate", out / "scenario.yaml", "--out", tmp_path / "again")
    assert digest(tmp_path / "again") == digest(out)


@pytest.mark.parametrize("fmt", ["bag2", "pcap"])
def test_bag_and_packet_output(tmp_path: Path, fmt: str):
    run_lopf("simulate", "standing", "--frames", 3, "--format", fmt, "--out", tmp_path / "o")
    path = tmp_path / "o" / ("standing" if fmt == "bag2" else "standing.pcap")
    frames = list(open_source(path))
    assert len(frames) >= 3 and all(len(f) > 15_000 for f in frames[:3])
    if fmt == "pcap":  # the packet stream decodes into the same turns as the simulated sweeps
        sim = Simulation(make_scenario("standing", frames=3))
        for k in range(3):
            sweep, _ = sim.frame(k)
            assert abs(len(frames[k]) - len(sweep)) < 0.02 * len(sweep)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["simulate", "nowhere", "--out", "{tmp}/a"], "unknown scenario 'nowhere'"),
        (["simulate", "crossing", "--sensor", "lidar9000", "--out", "{tmp}/a"], "unknown sensor 'lidar9000'"),
        (["simulate", "crossing", "--seed", "abc", "--out", "{tmp}/a"], "Invalid value for '--seed'"),
        (["simulate", "crossing", "--format", "las", "--out", "{tmp}/a"], "unknown output format 'las'"),
        (["simulate", "crossing", "--out", "{tmp}/full"], "exists and is not an empty folder"),
        (["simulate", "{tmp}/bad.yaml", "--out", "{tmp}/a"], "bad.yaml: people.0.height_m"),
        (["simulate", "{tmp}/shy.yaml", "--out", "{tmp}/a"], "shy.yaml: give_way_m: Input should be greater than"),
        (["simulate", "crossing", "--fly", "--out", "{tmp}/a"], "No such option: --fly"),
    ],
)
def test_simulate_bad_input(tmp_path: Path, args, needle):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "mine.txt").write_text("keep me")
    spec = make_scenario("crossing", frames=2)
    doc = spec.model_dump(mode="json")
    doc["people"][0]["height_m"] = 9.0
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(doc))
    doc = spec.model_dump(mode="json") | {"give_way_m": -1.0}
    (tmp_path / "shy.yaml").write_text(yaml.safe_dump(doc))
    proc = run_lopf(*[a.format(tmp=tmp_path) for a in args], check=False)
    assert proc.returncode == 2 and needle in proc.stderr, proc.stderr
    assert (tmp_path / "full" / "mine.txt").read_text() == "keep me"
    assert not (tmp_path / "a").exists()


def test_list_shows_the_suite():
    out = run_lopf("simulate", "--list").stdout
    for name in SUITE:
        assert name in out


def test_run_a_simulated_source_directly(tmp_path: Path):
    proc = run_lopf("run", "sim:crossing:3", "--n-frames", 5, "--out", tmp_path)
    assert "labelled frames: 5 of 5" in proc.stdout
    metrics = json.loads(next(tmp_path.iterdir()).joinpath("metrics.json").read_text())["labels"]
    assert metrics["frames_labelled"] == 5 and metrics["persons"] >= 5
    bad = run_lopf("info", "sim:crossing:x", check=False)
    assert bad.returncode == 2 and "the seed 'x' is not an integer" in bad.stderr


def test_scripted_robot_path_and_frozen_sweeps():
    spec = make_scenario("crossing", seed=1, frames=3)
    spec.robot = RobotSpec(
        mode="path", start=(0.0, 0.0, 0.0), path=[(0.0, 0.0), (3.0, 0.0)], speeds=[1.0], pauses=[0.0, 0.0]
    )
    sim = Simulation(spec)
    poses = [sim.frame(i)[1]["sensor_pose"] for i in range(3)]
    assert [round(p[0][3], 2) for p in poses] == [0.0, 0.1, 0.2]  # 1 m/s at 10 Hz
    moving, _ = sim.frame(1)
    spec.sweep_motion = False
    frozen, _ = Simulation(spec).frame(1)
    # a moving sensor sees the wall ahead come nearer during the sweep; a frozen one does not
    assert len(moving) != len(frozen) or not np.array_equal(moving.xyz, frozen.xyz)


@pytest.mark.parametrize("name", ["room-single", "cluttered-4", "campus-follow", "vibration"])
def test_the_trailing_robot_drives_and_turns_as_a_robot_can(name):
    """The scripted robot never jumps along the walker's path after a wait (it did, at up to 9 m/s) nor pivots
    at a sharp corner (up to 5 rad/s): at most 2 m/s and 1.5 rad/s of yaw, over many seeds. It is a unicycle:
    it never moves sideways or backwards (it did, at up to 2 m/s, while its heading lagged the path's turns),
    it speeds up at most 1.5 m/s² and brakes at most 3 m/s², and it keeps to the walker's path. Its turn rate
    changes by at most 3 rad/s² (it went from -1.5 to 1.5 rad/s in one 20 ms step while it waited beside a
    turning walker, which no robot does and which threw KISS-ICP's constant-velocity guess off by 17°)."""
    from lopf.sim.scenario import build

    dt = 0.05
    for seed in range(6):
        spec = make_scenario(name, seed=seed)
        _, robot = build(spec)
        t = np.arange(0.0, spec.frames / spec.rate_hz, dt)
        pose = np.array([robot.xy_yaw(s) for s in t])
        step = np.diff(pose[:, :2], axis=0)
        dyaw = (np.diff(pose[:, 2]) + np.pi) % (2 * np.pi) - np.pi
        mid = pose[:-1, 2] + dyaw / 2  # the heading halfway through each step
        ahead = (np.cos(mid) * step[:, 0] + np.sin(mid) * step[:, 1]) / dt
        sideways = (-np.sin(mid) * step[:, 0] + np.cos(mid) * step[:, 1]) / dt
        speed, turn = np.hypot(*step.T) / dt, np.abs(dyaw) / dt
        assert speed.max() < 2.0 * 1.02 and turn.max() < 1.5 * 1.02, (seed, speed.max(), turn.max())
        assert np.percentile(speed, 90) > 0.5  # and it does follow
        assert np.abs(sideways).max() < 0.05 and ahead.min() > -0.02, (seed, np.abs(sideways).max(), ahead.min())
        accel = np.diff(ahead) / dt
        assert accel.max() < 1.5 * 1.1 and accel.min() > -3.0 * 1.1, (seed, accel.max(), accel.min())
        turn_accel = np.abs(np.diff(dyaw)) / dt**2
        assert turn_accel.max() < 3.0 * 1.1, (seed, turn_accel.max())
        track = robot.track.at_arclength(np.arange(0.0, robot.track.length_m, 0.02))
        off = [np.hypot(*(track - p).T).min() for p in pose[::10, :2]]
        assert max(off) < 0.6, (seed, max(off))


@pytest.mark.parametrize("name", ["room-single", "cluttered-3", "cluttered-4", "standing"])
def test_a_lapping_target_starts_within_reach_of_the_automatic_selection(name):
    """The lap's target started at the first vertex past a drawn 1.5-2.3 m of the lap, which could lie 3.2 m
    from the robot, beyond target.grab_range_m (3 m): demo seed 103's target walked off and was never picked."""
    for seed in list(range(8)) + [103]:
        spec = make_scenario(name, seed=seed)
        target = next(p for p in spec.people if p.id == spec.target_id)
        d = np.hypot(target.path[0][0] - spec.robot.start[0], target.path[0][1] - spec.robot.start[1])
        assert 1.0 < d <= 2.8, (seed, d)


@pytest.mark.parametrize("name", ["side-by-side", "crowd", "campus-follow", "vibration"])
def test_a_trailed_target_is_not_boxed_in(name):
    """Where the target's random walk found no free leg that keeps clear of the trailing robot (at the edge of
    the area, or among things), it stood still for the rest of the run: campus-follow seed 2000 stood for 176 of
    180 s, side-by-side and crowd on a third of the seeds. Boxed in, it now takes shorter legs and may pass the
    robot closer; every seed's target walks for more than half the run (it pauses at random too)."""
    from lopf.sim.scenario import walk_path

    for seed in range(12):
        spec = make_scenario(name, seed=seed)
        path = walk_path(next(p for p in spec.people if p.id == spec.target_id))
        t = np.arange(0.0, spec.frames / spec.rate_hz, 0.1)
        speed = np.hypot(*np.diff(path.state(t)[0], axis=0).T) / 0.1
        assert (speed > 0.1).mean() > 0.5, (seed, (speed > 0.1).mean())
