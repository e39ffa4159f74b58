"""Laying out worlds: rooms, corridors, halls and a campus with their furniture or street things, free-space
tests, random walks through the free space, and random bodies."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lopf.sim.props import PROPS
from lopf.sim.scenario import PersonSpec, ThingSpec, WallSpec

INDOOR = ("shelf", "table", "chair", "box", "pillar", "door", "coat_rack")
OUTDOOR = ("tree", "pole", "signpost", "bin", "bush", "bench", "car", "bike")


@dataclass
class Layout:
    bounds: tuple[float, float, float, float]  # walkable x0, x1, y0, y1
    walls: list[WallSpec] = field(default_factory=list)
    things: list[ThingSpec] = field(default_factory=list)
    _rects: list[tuple[np.ndarray, np.ndarray, float]] = field(default_factory=list)  # centre, half size, yaw
    _reserved: list[tuple[np.ndarray, np.ndarray, float]] = field(default_factory=list)  # kept clear, not built

    def reserve_area(self, center, half_size) -> None:
        """Keep a rectangle clear of things placed from now on."""
        self._reserved.append((np.asarray(center, float), np.asarray(half_size, float), 0.0))

    def reserve(self, polyline, width: float = 1.0) -> None:
        """Keep a band along a polyline clear of things placed from now on (a scripted walk, a line of sight)."""
        pts = np.asarray(polyline, float)
        for a, b in zip(pts[:-1], pts[1:], strict=True):
            d = b - a
            self._reserved.append(
                ((a + b) / 2, np.array([np.hypot(*d) / 2 + width / 2, width / 2]), float(np.arctan2(d[1], d[0])))
            )

    def add_thing(self, rng, kind: str, x: float, y: float, yaw: float) -> None:
        seed = int(rng.integers(1 << 31))
        v = PROPS[kind](np.random.default_rng(seed)).vertices
        c, s = np.cos(yaw), np.sin(yaw)
        lo, hi = v[:, :2].min(0), v[:, :2].max(0)
        mid = (lo + hi) / 2
        center = np.array([x + c * mid[0] - s * mid[1], y + s * mid[0] + c * mid[1]])
        self.things.append(ThingSpec(kind=kind, x=round(x, 3), y=round(y, 3), yaw=round(yaw, 3), seed=seed))
        self._rects.append((center, (hi - lo) / 2, yaw))

    def add_wall(self, a, b, height: float = 2.6, thickness: float = 0.15, reflectivity: float = 50.0) -> None:
        a, b = np.asarray(a, float), np.asarray(b, float)
        self.walls.append(
            WallSpec(
                start=tuple(a.round(3)),
                end=tuple(b.round(3)),
                height_m=height,
                thickness_m=thickness,
                reflectivity=reflectivity,
            )
        )
        d = b - a
        self._rects.append(((a + b) / 2, np.array([np.hypot(*d) / 2, thickness / 2]), float(np.arctan2(d[1], d[0]))))

    def free(self, pts: np.ndarray, clearance: float = 0.4) -> np.ndarray:
        """(N,) True where a point is inside the bounds and `clearance` away from every wall and thing."""
        pts = np.atleast_2d(pts)
        x0, x1, y0, y1 = self.bounds
        ok = (
            (pts[:, 0] > x0 + clearance)
            & (pts[:, 0] < x1 - clearance)
            & (pts[:, 1] > y0 + clearance)
            & (pts[:, 1] < y1 - clearance)
        )
        rects = self._rects + self._reserved
        if not rects:
            return ok
        centers = np.array([r[0] for r in rects])
        halves = np.array([r[1] for r in rects]) + clearance
        c, s = np.cos([r[2] for r in rects]), np.sin([r[2] for r in rects])
        d = pts[:, None, :] - centers[None]
        lx, ly = np.abs(c * d[..., 0] + s * d[..., 1]), np.abs(-s * d[..., 0] + c * d[..., 1])
        inside = (lx < halves[:, 0]) & (ly < halves[:, 1])
        return ok & ~inside.any(axis=1)

    def segment_free(self, a, b, clearance: float = 0.4) -> bool:
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(2, int(np.hypot(*(b - a)) / 0.1))
        return bool(self.free(a + np.linspace(0, 1, n)[:, None] * (b - a), clearance).all())

    def sample_free(self, rng, clearance: float = 0.5, region=None, tries: int = 500) -> np.ndarray:
        x0, x1, y0, y1 = region or self.bounds
        for _ in range(tries):
            p = rng.uniform([x0, y0], [x1, y1])
            if self.free(p, clearance)[0]:
                return p
        raise RuntimeError("no free space found for a point")


def room(
    rng,
    width: float,
    length: float,
    n_things: int,
    origin=(0.0, 0.0),
    door_at: float | None = None,
    keep_clear=(),
    keep_area=None,
) -> Layout:
    """A closed room [0, length] × [-width/2, width/2] about `origin`, things mostly along the walls, none on the
    polylines of `keep_clear` nor in the rectangle `keep_area` (centre, half size)."""
    ox, oy = origin
    lay = Layout((ox, ox + length, oy - width / 2, oy + width / 2))
    corners = [(ox, oy - width / 2), (ox + length, oy - width / 2), (ox + length, oy + width / 2), (ox, oy + width / 2)]
    refl = round(float(rng.uniform(35, 70)), 1)
    for k in range(4):
        a, b = np.asarray(corners[k]), np.asarray(corners[(k + 1) % 4])
        if door_at is not None and k == 1:  # a door gap in the far wall, at y = door_at
            gap = np.array([ox + length, door_at])
            lay.add_wall(a, gap - [0, 0.5], reflectivity=refl)
            lay.add_wall(gap + [0, 0.5], b, reflectivity=refl)
        else:
            lay.add_wall(a, b, reflectivity=refl)
    for line in keep_clear:
        lay.reserve(line)
    if keep_area is not None:
        lay.reserve_area(*keep_area)
    furnish(rng, lay, n_things)
    lay._reserved.clear()
    return lay


def furnish(rng, lay: Layout, n_things: int, kinds=INDOOR, wall_fraction: float = 0.85) -> None:
    x0, x1, y0, y1 = lay.bounds
    for _ in range(n_things):
        kind = str(rng.choice(kinds))
        for _attempt in range(30):
            if rng.random() < wall_fraction:  # against a wall, facing into the room
                side = int(rng.integers(4))
                u = rng.uniform(0.1, 0.9)
                x, y, yaw = [
                    (x0 + u * (x1 - x0), y0 + 0.45, 0.0),
                    (x0 + u * (x1 - x0), y1 - 0.45, np.pi),
                    (x0 + 0.45, y0 + u * (y1 - y0), -np.pi / 2),
                    (x1 - 0.45, y0 + u * (y1 - y0), np.pi / 2),
                ][side]
            else:
                x, y = rng.uniform([x0 + 1.0, y0 + 1.0], [x1 - 1.0, y1 - 1.0])
                yaw = rng.uniform(-np.pi, np.pi)
            if lay.free(np.array([x, y]), 0.25)[0]:
                lay.add_thing(rng, kind, float(x), float(y), float(yaw))
                break


def corridor(rng, length: float, width: float, n_things: int) -> Layout:
    lay = Layout((-1.0, length, -width / 2, width / 2))
    refl = round(float(rng.uniform(35, 70)), 1)
    lay.add_wall((-1.0, -width / 2), (length, -width / 2), reflectivity=refl)
    lay.add_wall((-1.0, width / 2), (length, width / 2), reflectivity=refl)
    lay.add_wall((length, -width / 2), (length, width / 2), reflectivity=refl)
    lay.add_wall((-1.0, -width / 2), (-1.0, width / 2), reflectivity=refl)
    for _ in range(n_things):  # doors, boxes, pillars, bins against the walls
        kind = str(rng.choice(("door", "box", "pillar", "bin", "coat_rack", "chair")))
        side = rng.choice([-1, 1])
        x = float(rng.uniform(3.0, length - 1.0))
        y = side * (width / 2 - 0.35)
        if lay.free(np.array([x, y]), 0.2)[0]:
            lay.add_thing(rng, kind, x, float(y), 0.0 if side < 0 else float(np.pi))
    return lay


def campus(rng, size: float) -> Layout:
    """An open area with buildings, a row of parked cars, trees, poles, signs, bins, bushes, benches, bikes."""
    h = size / 2
    lay = Layout((-h, h, -h, h))
    for _ in range(int(rng.integers(2, 5))):  # building facades
        a = rng.uniform(-h + 5, h - 5, 2)
        ang = rng.choice([0.0, np.pi / 2]) + rng.normal(0, 0.05)
        b = a + rng.uniform(10, 25) * np.array([np.cos(ang), np.sin(ang)])
        if lay.segment_free(a, b, 3.0):
            lay.add_wall(
                a,
                np.clip(b, -h + 1, h - 1),
                height=float(rng.uniform(5, 10)),
                thickness=0.4,
                reflectivity=float(rng.uniform(30, 70)),
            )
    y_road = float(rng.uniform(-h * 0.6, h * 0.6))
    for x in np.arange(-h + 6, h - 6, 5.5)[: int(rng.integers(4, 9))]:  # parked cars along a street
        if lay.free(np.array([x, y_road]), 1.5)[0]:
            lay.add_thing(rng, "car", float(x + rng.normal(0, 0.3)), y_road, float(rng.normal(0, 0.05)))
    counts = {
        "tree": (15, 30),
        "pole": (8, 16),
        "signpost": (3, 8),
        "bin": (5, 10),
        "bush": (8, 16),
        "bench": (4, 8),
        "bike": (4, 10),
    }
    for kind, (lo, hi) in counts.items():
        for _ in range(int(rng.integers(lo, hi))):
            try:
                p = lay.sample_free(rng, 1.2)
            except RuntimeError:
                break
            lay.add_thing(rng, kind, float(p[0]), float(p[1]), float(rng.uniform(-np.pi, np.pi)))
    return lay


@dataclass
class Follower:
    """A robot trailing a walker along the walker's path, `distance_m` of path behind, from `start`."""

    start: np.ndarray
    distance_m: float
    min_gap_m: float = 1.0


def random_walk(
    rng,
    lay: Layout,
    start,
    legs: int,
    speed=(0.4, 1.7),
    leg_m=(1.5, 5.0),
    pause_p: float = 0.2,
    pause_s=(0.5, 3.0),
    clearance: float = 0.45,
    first_heading: float | None = None,
    follower: Follower | None = None,
    walked: list | None = None,
):
    """(points, speeds, pauses) of a walk of up to `legs` straight legs through free space from `start`.

    With a `follower`, no leg comes closer than its gap to where the follower will be while the leg is walked
    (the walker never doubles back onto the robot); `walked` is the walk so far, ending at `start`."""
    pts = [np.asarray(p, float) for p in (walked or [start])]
    n_before = len(pts)
    for k in range(legs):
        for attempt in range(160):
            if k == 0 and first_heading is not None and attempt < 20:  # straight on, shorter if need be
                ang = first_heading
                length = leg_m[1] - (leg_m[1] - min(leg_m[0], 2.0)) * attempt / 19
            else:
                ang = rng.uniform(-np.pi, np.pi)
                length = rng.uniform(*leg_m) * (1.0 if attempt < 40 else 0.6 if attempt < 60 else 0.3)
            nxt = pts[-1] + length * np.array([np.cos(ang), np.sin(ang)])
            gap = None if attempt < 60 else 0.5  # boxed in (at an edge, say): shorter legs, and a turn that passes
            # the robot closer
            if lay.segment_free(pts[-1], nxt, clearance) and (follower is None or _clear_of(follower, pts, nxt, gap)):
                pts.append(nxt)
                break
        else:
            break  # boxed in: the walk ends here
    new = pts[n_before - 1 :]
    speeds = rng.uniform(*speed, len(new) - 1).round(3).tolist()
    pauses = [0.0] + [float(rng.uniform(*pause_s)) if rng.random() < pause_p else 0.0 for _ in new[1:]]
    return [tuple(p.round(3)) for p in new], speeds, [round(p, 3) for p in pauses]


def _clear_of(f: Follower, pts: list[np.ndarray], nxt: np.ndarray, gap: float | None = None) -> bool:
    """Whether walking pts[-1] -> nxt keeps the walker `gap` (default: min_gap_m) from the follower trailing on the
    track."""
    gap = f.min_gap_m if gap is None else gap
    track = np.vstack([f.start, *pts])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(track, axis=0), axis=1))])
    leg = nxt - pts[-1]
    length = float(np.hypot(*leg))
    for a in np.linspace(0.0, min(length, f.distance_m), 12):
        s = arc[-1] + a - f.distance_m  # where the follower is on the track when the walker is a along the leg
        if s <= 0 or s >= arc[-1]:
            continue
        robot = np.array([np.interp(s, arc, track[:, 0]), np.interp(s, arc, track[:, 1])])
        if np.hypot(*(pts[-1] + a / length * leg - robot)) < gap:
            return False
    return True


def loop_walk(
    rng,
    lay: Layout,
    seconds: float,
    center,
    radii,
    speed=(0.3, 1.4),
    pause_p: float = 0.1,
    pause_s=(0.5, 2.5),
    clearance: float = 0.45,
):
    """(points, speeds, pauses) of laps around `center`, each an ellipse of random radii up to `radii` (the
    last one that fitted when none does), walked one way: in a small room, a walk that a robot can trail
    without the walker doubling back onto it (a lap turns 36° at each of its 10 corners)."""
    c, radii = np.asarray(center, float), np.asarray(radii, float)
    direction = float(rng.choice([-1.0, 1.0]))
    phase = float(rng.uniform(0, 2 * np.pi))
    pts: list[np.ndarray] = []
    walked_s, last_r = 0.0, None
    while walked_s < seconds:
        tries = [rng.uniform(0.65 * radii, radii) for _ in range(30)] + ([last_r] if last_r is not None else [])
        for r in tries:
            k = np.arange(1 if pts else 0, 11)
            ang = phase + direction * 2 * np.pi * k / 10
            lap = c + r * np.stack([np.cos(ang), np.sin(ang)], 1)
            chain = ([pts[-1]] if pts else []) + list(lap)
            if lay.free(lap, clearance).all() and all(
                lay.segment_free(a, b, clearance) for a, b in zip(chain[:-1], chain[1:], strict=True)
            ):
                break
        else:
            break  # no lap fits: stand where the walk ends
        last_r = r
        for p in lap:
            if pts:
                walked_s += float(np.hypot(*(p - pts[-1]))) / float(np.mean(speed))
            pts.append(p)
    if len(pts) < 2:
        return [], [], []
    speeds = rng.uniform(*speed, len(pts) - 1).round(3).tolist()
    pauses = [0.0] + [float(rng.uniform(*pause_s)) if rng.random() < pause_p else 0.0 for _ in pts[1:]]
    return [tuple(p.round(3)) for p in pts], speeds, [round(p, 3) for p in pauses]


def random_body(rng) -> dict:
    return {
        "height_m": round(float(np.clip(rng.normal(1.72, 0.1), 1.5, 2.0)), 3),
        "build": round(float(rng.uniform(0.85, 1.25)), 3),
        "shirt": round(float(rng.uniform(5, 85)), 1),
        "trousers": round(float(rng.uniform(5, 60)), 1),
        "skin": round(float(rng.uniform(30, 60)), 1),
        "carry": str(rng.choice(["none", "backpack", "handbag", "box"], p=[0.6, 0.2, 0.12, 0.08])),
    }


def person(rng, pid: int, path, speeds, pauses, start_s: float = 0.0, **body) -> PersonSpec:
    return PersonSpec(id=pid, path=path, speeds=speeds, pauses=pauses, start_s=start_s, **(random_body(rng) | body))
