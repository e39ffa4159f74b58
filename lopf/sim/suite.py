"""The named scenario suite. Each scenario is generated from a seed and names its target, who at the start
stands or walks as the nearest person in front of the robot, within 3 m: a following task starts that way."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lopf.errors import ConfigError
from lopf.sim.layout import Follower, Layout, campus, corridor, furnish, loop_walk, person, random_walk, room
from lopf.sim.scenario import GroundSpec, RobotSpec, ScenarioSpec, VibrationSpec


@dataclass(frozen=True)
class Entry:
    make: Callable[[np.random.Generator], dict]
    description: str
    frames: int


def start_pair(rng, lay: Layout, dist=(1.5, 2.4), clearance: float = 0.45, ahead_m: float = 2.0):
    """(target start, heading, robot start (x, y, yaw)): the robot behind the target, facing it, with room for
    the target to walk `ahead_m` straight on."""
    for _ in range(2000):
        p = lay.sample_free(rng, max(0.5, clearance))
        h = rng.uniform(-np.pi, np.pi)
        u = np.array([np.cos(h), np.sin(h)])
        robot = p - rng.uniform(*dist) * u
        if (
            lay.free(robot, 0.45)[0]
            and lay.segment_free(robot, p, 0.4)
            and lay.segment_free(p, p + ahead_m * u, clearance)
        ):
            return p, float(h), (round(float(robot[0]), 3), round(float(robot[1]), 3), round(float(h), 3))
    raise RuntimeError("no place for the robot behind the target")


def walk_for(rng, lay: Layout, start, seconds: float, first_heading=None, **kw):
    """A random walk long enough to last `seconds` (the walker stands at the end if boxed in)."""
    path, speeds, pauses = random_walk(rng, lay, start, 2, first_heading=first_heading, **kw)
    while _duration(path, speeds, pauses) < seconds and len(path) < 400:
        more, s2, p2 = random_walk(rng, lay, path[-1], 4, walked=path, **kw)
        if len(more) == 1:
            break
        path, speeds, pauses = path + more[1:], speeds + s2, pauses + p2[1:]
    pauses[-1] = round(pauses[-1] + max(0.0, seconds - _duration(path, speeds, pauses)), 3)
    return path, speeds, pauses


def _duration(path, speeds, pauses) -> float:
    seg = np.linalg.norm(np.diff(np.asarray(path), axis=0), axis=1) if len(path) > 1 else np.zeros(0)
    return float(np.sum(seg / np.maximum(speeds, 1e-6)) + np.sum(pauses))


def others(rng, lay: Layout, robot_xy, n: int, seconds: float, first_id: int = 2, min_dist: float = 3.5, region=None):
    """n more people walking at random, each starting farther from the robot than the target."""
    out = []
    for k in range(n):
        for _ in range(200):
            p = lay.sample_free(rng, 0.6, region)
            if np.hypot(*(p - robot_xy)) >= min_dist:
                break
        out.append(person(rng, first_id + k, *walk_for(rng, lay, p, seconds)))
    return out


def indoor_ground(rng) -> GroundSpec:
    return GroundSpec(
        slope=(round(float(rng.normal(0, 0.004)), 4), round(float(rng.normal(0, 0.004)), 4)),
        reflectivity=round(float(rng.uniform(12, 40)), 1),
    )


def outdoor_ground(rng) -> GroundSpec:
    slope = rng.normal(0, 0.025, 2).clip(-0.05, 0.05)  # up to about 3°
    waves = [
        (
            round(float(rng.uniform(0.01, 0.06)), 3),
            *(rng.normal(0, 0.6, 2).round(3).tolist()),
            round(float(rng.uniform(0, 6.28)), 3),
        )
        for _ in range(3)
    ]
    return GroundSpec(slope=tuple(slope.round(4)), waves=waves, reflectivity=round(float(rng.uniform(10, 35)), 1))


def _trailing(lay, rng, seconds, n_others=0, **walk):
    """The target walks at random, never doubling back onto the robot trailing it; others walk at random."""
    t0, h, robot = start_pair(rng, lay)
    gap = round(float(rng.uniform(1.2, 1.8)), 2)
    follower = Follower(np.array(robot[:2]), gap)
    target = person(rng, 1, *walk_for(rng, lay, t0, seconds, first_heading=h, follower=follower, **walk))
    start_d = float(np.hypot(*(t0 - robot[:2])))
    people = [target] + others(rng, lay, np.array(robot[:2]), n_others, seconds, min_dist=start_d + 1.0)
    return people, RobotSpec(mode="trail", start=robot, trail_distance_m=gap)


START_MAX_M = 2.8  # a lapping target starts at most this far from the robot (target.grab_range_m is 3 m)


def _lapping(lay, rng, seconds, center, radii, n_others=0):
    """In a small room the target laps its middle and the robot trails, starting on the lap 1.5-2.3 m behind;
    others walk at random."""
    for _ in range(40):
        path, speeds, pauses = loop_walk(rng, lay, seconds + 5.0, center, radii)
        if len(path) < 4:
            continue
        pts = np.asarray(path)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        k = int(np.searchsorted(arc, rng.uniform(1.5, 2.3)))  # the target starts at vertex k, the robot at 0
        robot, start = pts[0], pts[k]
        # vertex k lies past the drawn arc, and can lie beyond the automatic selection's reach (3 m): the target
        # would walk off unpicked
        far = np.hypot(*(start - robot)) > START_MAX_M
        if k >= len(pts) - 2 or far or not lay.segment_free(robot, start, 0.35):
            continue
        h = float(np.arctan2(*(start - robot)[::-1]))
        people = [person(rng, 1, path[k:], speeds[k:], pauses[k:])]
        people += others(rng, lay, robot, n_others, seconds, min_dist=float(np.hypot(*(start - robot))) + 1.0)
        robot_spec = RobotSpec(
            mode="trail",
            start=(round(float(robot[0]), 3), round(float(robot[1]), 3), round(h, 3)),
            trail_distance_m=round(float(rng.uniform(1.2, 1.6)), 2),
        )
        return people, robot_spec
    raise RuntimeError("no lap with room for the robot behind the target")


def _furnished_lap(rng, furnish_room, lap, n_others=0, seconds=62.0):
    """A room (furnish_room(rng)) with a lap for the target; the room is furnished anew, a few times at most,
    when its things leave no lap with room for the robot behind the target."""
    for _ in range(7):
        lay = furnish_room(rng)
        try:
            return (lay, *_lapping(lay, rng, seconds, *lap, n_others=n_others))
        except RuntimeError:
            continue
    raise RuntimeError("no furnishing of the room leaves a lap with room for the robot behind the target")


def room_single(rng):
    lap = ((3.0, 0.0), (1.5, 1.1))
    lay, people, robot = _furnished_lap(
        rng,
        lambda r: room(r, width=5.0, length=6.0, n_things=int(r.integers(8, 13)), keep_area=(lap[0], (1.8, 1.4))),
        lap,
    )
    return dict(lay=lay, people=people, robot=robot, ground=indoor_ground(rng))


def corridor_range(rng):
    lay = corridor(rng, length=40.0, width=float(rng.uniform(2.6, 3.4)), n_things=int(rng.integers(6, 12)))
    v = float(rng.uniform(1.0, 1.3))
    y = float(rng.uniform(-0.3, 0.3))
    target = person(rng, 1, [(2.0, 0.0), (31.0, y)], [round(v, 3)], [1.0, 5.0])
    return dict(
        lay=lay, people=[target], robot=RobotSpec(mode="static", start=(0.0, 0.0, 0.0)), ground=indoor_ground(rng)
    )


def cluttered(n_people: int):
    def make(rng):
        lap = ((5.0, 0.0), (2.8, 2.0))
        lay, people, robot = _furnished_lap(
            rng,
            lambda r: room(r, width=8.0, length=10.0, n_things=int(r.integers(16, 24)), keep_area=(lap[0], (2.9, 2.1))),
            lap,
            n_others=n_people - 1,
        )
        return dict(lay=lay, people=people, robot=robot, ground=indoor_ground(rng))

    return make


def hall(rng, width=10.0, length=12.0, n_things=8) -> Layout:
    lay = room(rng, width=width, length=length, n_things=0, origin=(-1.0, 0.0))
    furnish(rng, lay, n_things, wall_fraction=1.0)
    return lay


def crossing(rng):
    lay = hall(rng)
    d0 = float(rng.uniform(1.8, 2.6))
    far = float(rng.uniform(5.0, 6.5))
    target = person(
        rng,
        1,
        [(d0, 0.0), (far, 0.0), (far, 2.0), (far, -2.0), (far, 0.0), (d0 + 1, 0.0)],
        rng.uniform(0.9, 1.3, 5).round(3).tolist(),
        [1.0, 0.5, 0.5, 0.5, 0.5, 2.0],
    )
    crossers, starts = [], []
    for k in range(int(rng.integers(2, 4))):
        x = float(rng.uniform(1.8, far - 1.2))
        sgn = 1 if k % 2 == 0 else -1
        for _ in range(20):  # not standing in another crosser waiting on the same side
            if all(abs(x - x2) >= 0.5 for x2, s2 in starts if s2 == sgn):
                break
            x = float(rng.uniform(1.8, far - 1.2))
        starts.append((x, sgn))
        crossers.append(
            person(
                rng,
                2 + k,
                [(x, 3.6 * sgn), (x, -3.6 * sgn), (x + 0.3, 3.6 * sgn)],
                rng.uniform(1.0, 1.8, 2).round(3).tolist(),
                [0.0, 1.0, 0.0],
                start_s=round(float(rng.uniform(2.0, 10.0)), 2),
            )
        )
    return dict(
        lay=lay,
        people=[target, *crossers],
        robot=RobotSpec(mode="static", start=(0.0, 0.0, 0.0)),
        ground=indoor_ground(rng),
    )


def occlusion(rng):
    lay = hall(rng)
    wall_x, behind_x = 4.0, float(rng.uniform(5.8, 6.5))
    v = float(rng.uniform(1.0, 1.4))
    hidden_s = float(rng.uniform(1.3, 2.8))
    # the wall's shadow at behind_x spans hidden_s × v: half the wall is that, scaled back to the wall
    half = hidden_s * v / 2 * wall_x / behind_x
    lay.add_wall((wall_x, -half), (wall_x, half), height=2.2, thickness=0.12, reflectivity=float(rng.uniform(30, 70)))
    side = 2.6
    path = [(2.2, -0.2), (2.4, -side), (behind_x, -side), (behind_x, side), (2.4, side), (2.2, 0.3)]
    target = person(rng, 1, path, [0.9, v, v, v, 0.9], [1.0, 0.0, 0.0, 0.0, 0.0, 3.0])
    return dict(
        lay=lay, people=[target], robot=RobotSpec(mode="static", start=(0.0, 0.0, 0.0)), ground=indoor_ground(rng)
    )


def leave_reenter(rng):
    side = float(rng.choice([-1, 1]))
    path = [(2.2, 0.0), (6.4, 0.0), (7.6, 0.0), (9.5, 1.8 * side), (7.6, 0.0), (6.4, 0.0), (3.0, 0.4 * side)]
    lay = room(
        rng,
        width=6.0,
        length=8.0,
        n_things=int(rng.integers(4, 8)),
        origin=(-1.0, 0.0),
        door_at=0.0,
        keep_clear=[[(0.0, 0.0), (7.0, 0.0)], path[-2:]],
    )
    refl = float(rng.uniform(35, 70))
    for a, b in (((7.0, -3.0), (13.0, -3.0)), ((13.0, -3.0), (13.0, 3.0)), ((7.0, 3.0), (13.0, 3.0))):
        lay.add_wall(a, b, reflectivity=refl)  # the room next door
    wait = float(rng.uniform(5.5, 9.0))
    target = person(rng, 1, path, rng.uniform(0.9, 1.3, 6).round(3).tolist(), [1.0, 0.0, 0.0, wait, 0.0, 0.0, 3.0])
    return dict(
        lay=lay,
        people=[target],
        robot=RobotSpec(mode="static", start=(0.0, 0.0, 0.0)),
        extent=(-2.0, 14.0, -4.0, 4.0),
        ground=indoor_ground(rng),
    )


def standing(rng):
    lap = ((5.0, 0.0), (2.8, 2.0))
    lay, people, robot = _furnished_lap(
        rng,
        lambda r: room(r, width=8.0, length=10.0, n_things=int(r.integers(8, 14)), keep_area=(lap[0], (2.9, 2.1))),
        lap,
        n_others=1,
        seconds=40.0,
    )
    target = people[0]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(np.asarray(target.path), axis=0), axis=1))])
    k = int(np.searchsorted(arc, rng.uniform(3.0, 6.0)))  # a few metres on, the target stands still
    target.pauses[k] = round(float(rng.uniform(10.0, 12.0)), 2)
    return dict(lay=lay, people=people, robot=robot, ground=indoor_ground(rng))


def side_by_side(rng):
    lay = hall(rng, width=12.0, length=14.0)
    t0, h, robot = start_pair(rng, lay, clearance=1.3, ahead_m=3.0)
    path, speeds, pauses = walk_for(
        rng,
        lay,
        t0,
        35.0,
        first_heading=h,
        clearance=1.3,
        leg_m=(3.0, 6.0),
        follower=Follower(np.array(robot[:2]), 1.5),
    )
    gap = float(rng.uniform(0.55, 0.8)) * float(rng.choice([-1, 1]))
    pts = np.asarray(path)
    d = np.gradient(pts, axis=0)
    normal = np.stack([-d[:, 1], d[:, 0]], 1) / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    companion = [tuple(p.round(3)) for p in pts + gap * normal]
    return dict(
        lay=lay,
        people=[person(rng, 1, path, speeds, pauses), person(rng, 2, companion, speeds, pauses)],
        robot=RobotSpec(mode="trail", start=robot),
        ground=indoor_ground(rng),
    )


def crowd(rng):
    lay = hall(rng, width=14.0, length=16.0, n_things=10)
    people, robot = _trailing(lay, rng, 42.0, n_others=int(rng.integers(7, 12)))
    return dict(lay=lay, people=people, robot=robot, ground=indoor_ground(rng))


def campus_follow(rng):
    lay = campus(rng, 90.0)
    people, robot = _trailing(
        lay, rng, 185.0, n_others=int(rng.integers(4, 7)), leg_m=(5.0, 15.0), speed=(1.0, 1.8), pause_p=0.1
    )
    return dict(lay=lay, people=people, robot=robot, ground=outdoor_ground(rng), extent=(-85.0, 85.0, -85.0, 85.0))


def vibration(rng):
    lay = campus(rng, 50.0)
    people, robot = _trailing(lay, rng, 32.0, n_others=2, leg_m=(3.0, 8.0))
    robot.vibration = VibrationSpec(
        roll_deg=round(float(rng.uniform(2, 4)), 2),
        pitch_deg=round(float(rng.uniform(1.5, 3)), 2),
        bounce_m=round(float(rng.uniform(0.01, 0.03)), 3),
        freq_hz=round(float(rng.uniform(2.0, 3.0)), 2),
    )
    return dict(lay=lay, people=people, robot=robot, ground=outdoor_ground(rng), extent=(-55.0, 55.0, -55.0, 55.0))


SUITE = {
    "room-single": Entry(room_single, "one person walks at random in a cluttered 30 m² room; the robot trails", 600),
    "corridor-range": Entry(corridor_range, "a person walks away to 30 m down a corridor; the robot stands", 300),
    "cluttered-3": Entry(cluttered(3), "three people among many things in a 10 × 8 m room; the robot trails", 600),
    "cluttered-4": Entry(cluttered(4), "four people among many things in a 10 × 8 m room; the robot trails", 600),
    "crossing": Entry(crossing, "others cross between the standing robot and the target", 300),
    "occlusion": Entry(occlusion, "the target walks behind a wall, fully hidden for 1.3-2.8 s", 300),
    "leave-reenter": Entry(leave_reenter, "the target leaves through a door for over 5 s and comes back", 400),
    "standing": Entry(standing, "the target stands still for 10 s, then walks on; the robot trails", 300),
    "side-by-side": Entry(side_by_side, "the target walks beside a companion 0.55-0.8 m away", 300),
    "crowd": Entry(crowd, "8 to 12 people walk in a hall; the robot trails the target", 400),
    "campus-follow": Entry(campus_follow, "outdoors on uneven ground, the robot trails the target for 3 minutes", 1800),
    "vibration": Entry(vibration, "outdoors, the robot trails the target with a quadruped's vibration", 300),
}


def make_scenario(
    name: str,
    seed: int = 0,
    frames: int | None = None,
    sensor: str = "vlp16",
    rate_hz: float = 10.0,
    mount_height_m: float | None = None,
    tilt_deg: float | None = None,
) -> ScenarioSpec:
    if name not in SUITE:
        raise ConfigError(f"unknown scenario {name!r}; known: {', '.join(SUITE)}")
    entry = SUITE[name]
    rng = np.random.default_rng([seed, sum(map(ord, name))])
    parts = entry.make(rng)
    lay: Layout = parts["lay"]
    robot: RobotSpec = parts["robot"]
    if mount_height_m is not None:
        robot.mount_height_m = mount_height_m
    if tilt_deg is not None:
        robot.tilt_deg = tilt_deg
    x0, x1, y0, y1 = lay.bounds
    extent = parts.get("extent", (x0 - 1.0, x1 + 1.0, y0 - 1.0, y1 + 1.0))
    return ScenarioSpec(
        name=name,
        description=entry.description,
        seed=seed,
        sensor=sensor,
        rate_hz=rate_hz,
        frames=frames or entry.frames,
        extent=extent,
        ground=parts["ground"],
        walls=lay.walls,
        things=lay.things,
        people=parts["people"],
        robot=robot,
        target_id=1,
    )
