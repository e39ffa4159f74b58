"""Following: the controller as a pure function, the safety corridor, the unicycle and the closed loop."""

import numpy as np
import pytest

from lopf.config import load_config
from lopf.following.closed_loop import DrivenRobot, closed_loop_sim, run_closed_loop
from lopf.following.controller import (
    MIN_ARC_RADIUS_M,
    command,
    corridor_reach,
    obstacle_distance,
    path_curvature,
    safe_speed,
)
from lopf.pipeline import Follower
from lopf.sim.suite import make_scenario
from lopf.sim.world import Ground
from lopf.types import Command, CommandReason, TargetState, TargetStatus

CFG = load_config().following
NS = 1_000_000_000


def at(x, y, status=TargetStatus.TRACKING, v=(0.0, 0.0)) -> TargetState:
    return TargetState(status, 1, np.array([x, y, 0.0]), np.array([x, y, 0.0]), np.array(v))


def blocks(xyz, ground=None, target_xy=None) -> bool:
    """Whether the corridor holds an obstacle within `corridor_length_m`: no forward motion even from rest."""
    return obstacle_distance(xyz, ground, CFG, target_xy) < CFG.corridor_length_m


def moving(prev: Command) -> Command:
    return Command(prev.stamp_ns, 1.0, 0.0, CommandReason.FOLLOWING)


def test_follows_holds_and_turns_first():
    prev = Command(0, 0.0, 0.0, CommandReason.HOLDING)
    far = command(at(3.0, 0.0), prev, CFG, NS // 10, NS // 10)
    assert far.reason == CommandReason.FOLLOWING and far.v_mps == pytest.approx(CFG.max_accel_mps2 * 0.1)
    assert far.w_radps == 0.0 and far.target_id == 1 and far.state == "tracking"
    # in the dead bands: hold
    near = command(at(1.6, 0.1), prev, CFG, NS // 10, NS // 10)
    assert near.reason == CommandReason.HOLDING and near.v_mps == 0.0 and near.w_radps == 0.0
    # far off to the left: turn left, no forward motion
    side = command(at(1.0, 2.0), Command(0, 0.0, 0.0, CommandReason.HOLDING), CFG, 2 * NS, 2 * NS)
    assert side.v_mps == 0.0 and side.w_radps == pytest.approx(CFG.max_turn_radps)
    # a walker is followed at their speed: the feed-forward removes the standing lag
    walk = command(at(1.5, 0.0, v=(1.0, 0.0)), Command(0, 1.0, 0.0, CommandReason.FOLLOWING), CFG, NS, NS)
    assert walk.v_mps == pytest.approx(1.0)


def test_limits_on_speed_turn_rate_and_acceleration():
    c = Command(0, 0.0, 0.0, CommandReason.HOLDING)
    speeds = []
    for k in range(1, 40):
        c = command(at(10.0, -0.5), c, CFG, k * NS // 10, k * NS // 10)
        speeds.append(c.v_mps)
    assert max(speeds) == pytest.approx(CFG.max_speed_mps)
    assert np.all(np.diff(speeds) <= CFG.max_accel_mps2 * 0.1 + 1e-9)
    assert abs(c.w_radps) <= CFG.max_turn_radps


def test_it_brakes_harder_than_it_sets_off():
    """A target that stops dead ahead: the speed falls by max_decel_mps2, not by the gentler max_accel_mps2."""
    cfg = load_config(None, {"following": {"max_decel_mps2": 2.0}}).following
    c = Command(0, 1.0, 0.0, CommandReason.FOLLOWING)
    speeds = []
    for k in range(1, 8):
        c = command(at(1.0, 0.0), c, cfg, k * NS // 10, k * NS // 10)
        speeds.append(c.v_mps)
    assert speeds[0] == pytest.approx(1.0 - 2.0 * 0.1) and cfg.max_accel_mps2 * 0.1 < 0.2
    assert speeds[-1] == 0.0 and min(speeds) == 0.0  # and never backs away (max_reverse_mps 0)


@pytest.mark.parametrize(
    "target, now, reason",
    [
        (at(3.0, 0.0, TargetStatus.LOST), NS, CommandReason.TARGET_LOST),
        (TargetState(), NS, CommandReason.TARGET_LOST),
        (at(3.0, 0.0), NS + int(0.31 * NS), CommandReason.STALE_DATA),
    ],
)
def test_zero_at_once_when_lost_or_stale(target, now, reason):
    c = command(target, Command(NS - NS // 10, 1.0, 0.5, CommandReason.FOLLOWING), CFG, now, NS)
    assert (c.v_mps, c.w_radps, c.reason) == (0.0, 0.0, reason)


def test_obstacle_in_the_corridor_stops_forward_motion():
    box = np.random.default_rng(0).uniform([0.3, -0.1, -0.3], [0.5, 0.1, 0.3], (30, 3))
    assert blocks(box)
    assert not blocks(box, np.ones(len(box), bool)), "ground points are no obstacle"
    assert not blocks(box + [0, 1.0, 0]), "beside the corridor"
    assert not blocks(box, target_xy=np.array([0.4, 0.0])), "the target itself"
    assert not blocks(box[:3]), "a few noise points"
    ahead = obstacle_distance(box, None, CFG)
    assert 0.3 <= ahead <= 0.5 and ahead < CFG.corridor_length_m
    c = command(at(3.0, 0.0), Command(0, 1.0, 0.0, CommandReason.FOLLOWING), CFG, NS // 10, NS // 10, ahead)
    assert c.v_mps == 0.0 and c.reason == CommandReason.OBSTACLE
    assert c.to_json() == {
        "stamp_ns": NS // 10,
        "v_mps": 0.0,
        "w_radps": 0.0,
        "target_id": 1,
        "state": "tracking",
        "reason": "obstacle",
    }


def test_the_curved_corridor_bends_along_the_path_to_the_target():
    """With `corridor_curved` the corridor follows the arc that leaves the robot straight ahead and passes through
    the target: what lies on that arc is in the way, what lies straight ahead off it is not; with the target
    straight ahead (or lost) it is the straight corridor."""
    curved = CFG.model_copy(update={"corridor_curved": True})
    target = np.array([1.5, 1.0])  # 34 degrees to the left
    kappa = path_curvature(target)
    assert kappa == pytest.approx(2 * 1.0 / (1.5**2 + 1.0**2))
    r = 1 / kappa
    box = np.random.default_rng(2).uniform([-0.05, -0.05, -0.3], [0.05, 0.05, 0.3], (30, 3))
    # on the arc, 1.3 m along it and 0.5 m to the left: outside the straight corridor
    phi = 1.3 / r
    on_arc = box + [r * np.sin(phi), r * (1 - np.cos(phi)), 0]
    assert abs(on_arc[:, 1].mean()) > CFG.corridor_width_m / 2
    assert obstacle_distance(on_arc, None, CFG, target) == np.inf, "the straight corridor misses it"
    assert obstacle_distance(on_arc, None, curved, target) == pytest.approx(1.3, abs=0.08), "measured along the arc"
    # straight ahead, 1.2 m away: in the straight corridor, 0.5 m outside the arc's
    ahead = box + [1.2, -0.2, 0]
    assert obstacle_distance(ahead, None, CFG, target) == pytest.approx(1.2, abs=0.08)
    assert obstacle_distance(ahead, None, curved, target) == np.inf
    # the target itself, at the end of the arc, is no obstacle
    assert obstacle_distance(box + [*target, 0], None, curved, target) == np.inf
    # straight ahead, lost, or behind: the straight corridor
    for t in (np.array([2.0, 0.0]), np.array([2.0, 1e-9]), None, np.array([-1.0, 0.5])):
        assert path_curvature(t) == 0.0
        assert obstacle_distance(ahead, None, curved, t) == obstacle_distance(ahead, None, CFG, t)
    # a target close beside the robot bends it no tighter than MIN_ARC_RADIUS_M
    assert path_curvature(np.array([0.3, 0.6])) == pytest.approx(1 / MIN_ARC_RADIUS_M)
    assert path_curvature(np.array([0.3, -0.6])) == pytest.approx(-1 / MIN_ARC_RADIUS_M)
    # to the right, mirrored
    mirrored = on_arc * [1, -1, 1]
    assert obstacle_distance(mirrored, None, curved, target * [1, -1]) == pytest.approx(1.3, abs=0.08)
    # behind the robot the corridor stays straight
    assert obstacle_distance(box - [0.8, 0, 0], None, curved, target, behind=True) == pytest.approx(0.8, abs=0.08)


def test_an_obstacle_farther_ahead_slows_the_robot_to_a_speed_it_can_stop_from():
    """Beyond `corridor_length_m` an obstacle caps the speed at one from which the robot, after
    `corridor_reaction_s`, brakes to a stop that short of it; the corridor is searched as far as the stopping
    distance at the speed limit needs."""
    t, a, L = CFG.corridor_reaction_s, CFG.max_decel_mps2, CFG.corridor_length_m
    for d in (0.8, 1.2, 1.6):
        v = safe_speed(CFG, d)
        assert 0 < v < CFG.max_speed_mps and v * t + v * v / (2 * a) == pytest.approx(d - L)
    assert safe_speed(CFG, L - 0.01) == 0.0 and safe_speed(CFG, np.inf) == np.inf
    reach = corridor_reach(CFG)
    v = CFG.max_speed_mps
    assert reach == pytest.approx(L + v * t + v * v / (2 * a)) and reach > 1.5
    box = np.random.default_rng(1).uniform([0.0, -0.1, -0.3], [0.2, 0.1, 0.3], (30, 3))
    assert obstacle_distance(box + [1.3, 0, 0], None, CFG) == pytest.approx(1.3, abs=0.05)
    assert not blocks(box + [1.3, 0, 0]), "no stop at rest for an obstacle 1.3 m ahead"
    assert obstacle_distance(box + [reach + 0.1, 0, 0], None, CFG) == np.inf, "beyond the stopping distance"
    fast = Command(0, CFG.max_speed_mps, 0.0, CommandReason.FOLLOWING)
    c = command(at(5.0, 0.0), fast, CFG, NS // 10, NS // 10, 1.3)
    assert c.reason == CommandReason.OBSTACLE and c.v_mps == pytest.approx(safe_speed(CFG, 1.3))
    # braking for it is not softened by max_decel_mps2; speeding up to the cap is limited by max_accel_mps2
    assert CFG.max_speed_mps - c.v_mps > CFG.max_decel_mps2 * 0.1
    slow = command(at(5.0, 0.0), Command(0, 0.0, 0.0, CommandReason.HOLDING), CFG, NS // 10, NS // 10, 1.3)
    assert slow.v_mps == pytest.approx(CFG.max_accel_mps2 * 0.1)


def test_the_robot_stops_short_of_an_obstacle_it_comes_upon_at_full_speed():
    """The simulated base at the speed limit, a box 3 m ahead in the way to a target beyond it: the robot slows
    as it nears the box and stops about `corridor_length_m` short of it (one sweep and 50 ms late, braking at its
    own limit). Stopped only once the box is inside the corridor, as a fixed corridor would, it needs about 1 m to
    stop from full speed and runs into the box."""
    box = np.random.default_rng(2).uniform([0.0, -0.2, -0.3], [0.3, 0.2, 0.3], (40, 3))
    box_x = 3.0

    def drive(capped: bool) -> DrivenRobot:
        robot = DrivenRobot(Ground(), (0.0, 0.0, 0.0))
        robot.state[0][3] = CFG.max_speed_mps  # already at full speed
        cmd = Command(0, CFG.max_speed_mps, 0.0, CommandReason.FOLLOWING)
        for k in range(1, 60):
            x = robot.xy_yaw(k * 0.1)[0]
            ahead = obstacle_distance(box + [box_x - x, 0, 0], None, CFG)
            if not capped and ahead >= CFG.corridor_length_m:
                ahead = np.inf
            cmd = command(at(8.0 - x, 0.0), cmd, CFG, k * NS // 10, k * NS // 10, ahead)
            robot.drive(cmd, k * 0.1 + 0.05)
        return robot

    robot = drive(capped=True)
    x, _, _ = robot.xy_yaw(6.0)
    assert robot.speed(6.0)[0] == pytest.approx(0.0, abs=1e-6)
    assert box_x - CFG.corridor_length_m - 0.25 < x < box_x - 0.5 * CFG.corridor_length_m
    assert drive(capped=False).xy_yaw(6.0)[0] > box_x, "stopped inside the corridor only, it reaches the box"


def test_it_backs_away_from_a_target_too_close_only_ahead_and_not_into_what_is_behind():
    """With `max_reverse_mps` the robot backs away from a target nearer than the dead band, at that speed at most and
    from rest by `max_accel_mps2`; not while the target is off to a side (backing away brings it no farther); and an
    obstacle behind caps the backing speed as one ahead caps the forward speed."""
    cfg = load_config(None, {"following": {"max_reverse_mps": 0.3}}).following
    rest = Command(0, 0.0, 0.0, CommandReason.HOLDING)
    c = command(at(1.0, 0.0), rest, cfg, NS // 10, NS // 10)
    assert c.reason == CommandReason.FOLLOWING and c.v_mps == pytest.approx(-cfg.max_accel_mps2 * 0.1)
    back = Command(0, -0.3, 0.0, CommandReason.FOLLOWING)
    assert command(at(1.0, 0.0), back, cfg, NS // 10, NS // 10).v_mps == pytest.approx(-0.3)
    assert command(at(0.6, 0.8), rest, cfg, NS // 10, NS // 10).v_mps == 0.0, "the target beside: turn, no backing"
    assert command(at(1.0, 0.0), rest, CFG, NS // 10, NS // 10).v_mps == 0.0, "max_reverse_mps 0: never backs away"
    box = np.random.default_rng(3).uniform([-0.2, -0.1, -0.3], [0.0, 0.1, 0.3], (30, 3))
    assert obstacle_distance(box - [0.5, 0, 0], None, cfg, behind=True) == pytest.approx(0.5, abs=0.05)
    assert obstacle_distance(box - [0.5, 0, 0], None, cfg) == np.inf, "what is behind is not ahead"
    assert obstacle_distance(box + [1.0, 0, 0], None, cfg, behind=True) == np.inf, "nor the other way round"
    near = command(at(1.0, 0.0), back, cfg, NS // 10, NS // 10, behind_m=0.5)
    assert near.v_mps == 0.0 and near.reason == CommandReason.OBSTACLE
    d = 0.62  # the cap is lower than max_reverse_mps here: backing slows at once, unsoftened
    slowed = command(at(1.0, 0.0), back, cfg, NS // 10, NS // 10, behind_m=d)
    assert slowed.reason == CommandReason.OBSTACLE and slowed.v_mps == pytest.approx(-safe_speed(cfg, d))
    assert 0 < safe_speed(cfg, d) < 0.3 - cfg.max_decel_mps2 * 0.1

    # the simulated base: a target standing 0.6 m ahead, a box 1 m behind: it backs off, and stops short of the box
    def drive(box_behind: bool) -> DrivenRobot:
        robot, cmd = DrivenRobot(Ground(), (0.0, 0.0, 0.0)), rest
        for k in range(1, 60):
            x = robot.xy_yaw(k * 0.1)[0]
            behind = obstacle_distance(box - [1.0 + x, 0, 0], None, cfg, behind=True) if box_behind else np.inf
            cmd = command(at(0.6 - x, 0.0), cmd, cfg, k * NS // 10, k * NS // 10, behind_m=behind)
            robot.drive(cmd, k * 0.1 + 0.05)
        return robot

    robot = drive(box_behind=True)
    x = robot.xy_yaw(6.0)[0]
    assert robot.speed(6.0)[0] == pytest.approx(0.0, abs=1e-6)
    assert -(1.0 - 0.5 * cfg.corridor_length_m) < x < -(1.0 - cfg.corridor_length_m - 0.15)
    assert drive(box_behind=False).xy_yaw(6.0)[0] < -0.6, "without the box it backs off to the dead band"


def test_unicycle_follows_commands_within_its_limits():
    robot = DrivenRobot(Ground(), (0.0, 0.0, 0.0))
    robot.drive(Command(0, 1.0, 0.0, CommandReason.FOLLOWING), 0.0)
    x, y, yaw = robot.xy_yaw(2.0)
    # 1.5 m/s² to 1 m/s takes 2/3 s (1/3 m), then 4/3 s at 1 m/s
    assert x == pytest.approx(1 / 3 + 4 / 3, abs=0.02) and abs(y) < 1e-9 and yaw == 0.0
    robot.drive(Command(0, 0.0, 0.5, CommandReason.FOLLOWING), 2.0)
    _, _, yaw = robot.xy_yaw(5.0)
    assert yaw == pytest.approx(0.5 * 3.0 - 0.5**2 / (2 * 4.0), abs=0.01)  # 4 rad/s² to 0.5 rad/s


def test_closed_loop_robot_follows_the_target():
    """lopf drives the simulated robot: it keeps the person about distance_m ahead without touching anyone."""
    sim = closed_loop_sim(make_scenario("standing", seed=31, frames=120))
    start = np.array(sim.robot.xy_yaw(0.0)[:2])
    follower = Follower.from_config(load_config(None, {"odometry": {"mode": "truth"}}))
    try:
        stats = run_closed_loop(sim, follower, 120).summary()
    finally:
        follower.close()
    assert stats["commands"].get("following", 0) > 30
    assert np.linalg.norm(np.array(sim.robot.xy_yaw(12.0)[:2]) - start) > 1.0, "the robot did not move"
    assert stats["min_distance_target_m"] > 0.8
    assert stats["following_error_rms_m"] < 0.5


def test_closed_loop_with_a_fixed_latency_repeats_exactly():
    """The command acts a fixed time after its sweep, not after what this machine took: two runs are the same."""
    runs = []
    for _ in range(2):
        sim = closed_loop_sim(make_scenario("crossing", seed=32, frames=50))
        follower = Follower.from_config(load_config(None, {"odometry": {"mode": "truth"}}))
        commands = []
        try:
            run_closed_loop(
                sim, follower, 50, lambda f, rec, r, out=commands: out.append((r.command.v_mps, r.command.w_radps))
            )
        finally:
            follower.close()
        runs.append((commands, sim.robot.xy_yaw(5.0)))
    assert runs[0] == runs[1]
    assert any(v != 0.0 for v, _ in runs[0][0]), "the robot never moved"


def test_demo_over_several_seeds(tmp_path):
    """scripts/demo_seeds.py runs the closed-loop demo seed by seed, each into its own results folder."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    from conftest import ROOT

    script = [sys.executable, str(ROOT / "scripts" / "demo_seeds.py")]
    args = ["--seconds", "4", "--jobs", "2", "--out", str(tmp_path)]
    proc = subprocess.run([*script, "--seeds", "0-1", *args, "--json"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(proc.stdout)
    assert [r["seed"] for r in rows] == [0, 1] and len({r["folder"] for r in rows}) == 2
    for r in rows:
        assert 0 <= r["tt"] <= 1 and sum(r["commands"].values()) == 40
        assert json.loads((Path(r["folder"]) / "metrics.json").read_text())["scenario"]["seed"] == r["seed"]
    table = subprocess.run([*script, "--seeds", "1", *args], capture_output=True, text=True, timeout=600).stdout
    assert table.startswith("| seed | TT |") and "| 1 | " in table and "of 1 seeds meet the goal" in table
    bad = subprocess.run([*script, "--seeds", "a-b"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "is not a range" in bad.stderr
