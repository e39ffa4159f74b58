"""A scenario as data: the world, its people and the robot, all parameters resolved, saved as YAML and
loaded back (`lopf simulate scenario.yaml` replays an edited one). `build(spec)` makes the World and Robot."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from lopf.errors import ConfigError
from lopf.sim.meshes import pose
from lopf.sim.people import CARRY, Body, GiveWay, Person, keep_apart
from lopf.sim.people import Path as WalkPath
from lopf.sim.props import PROPS, wall
from lopf.sim.robot import Mount, PathRobot, Robot, StaticRobot, TrailingRobot, Vibration
from lopf.sim.world import Ground, Thing, World

Point = tuple[float, float]


class Spec(BaseModel):
    model_config = ConfigDict(extra="forbid")


class PersonSpec(Spec):
    id: int = Field(ge=1, lt=1000)
    height_m: float = Field(1.75, ge=1.4, le=2.1)
    build: float = Field(1.0, ge=0.7, le=1.4)
    shirt: float = Field(40.0, ge=0, le=255, description="reflectivity of the upper clothing")
    trousers: float = Field(30.0, ge=0, le=255)
    skin: float = Field(45.0, ge=0, le=255)
    carry: Literal[CARRY] = "none"  # type: ignore[valid-type]
    path: list[Point] = Field(min_length=1)
    speeds: list[float] = Field(default_factory=list, description="m/s per path segment")
    pauses: list[float] = Field(default_factory=list, description="s standing at each path point")
    start_s: float = 0.0


class ThingSpec(Spec):
    kind: str
    x: float
    y: float
    yaw: float = 0.0
    seed: int = 0


class WallSpec(Spec):
    start: Point
    end: Point
    height_m: float = 2.6
    thickness_m: float = 0.15
    reflectivity: float = 50.0


class GroundSpec(Spec):
    slope: Point = (0.0, 0.0)
    waves: list[tuple[float, float, float, float]] = Field(default_factory=list)
    reflectivity: float = 25.0


class VibrationSpec(Spec):
    roll_deg: float = 3.0
    pitch_deg: float = 2.0
    bounce_m: float = 0.02
    freq_hz: float = 2.5


class RobotSpec(Spec):
    mode: Literal["static", "path", "trail"] = "static"
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)  # x, y, yaw
    path: list[Point] = Field(default_factory=list)
    speeds: list[float] = Field(default_factory=list)
    pauses: list[float] = Field(default_factory=list)
    trail_distance_m: float = 1.5
    mount_height_m: float = Field(0.9, gt=0.1, le=3.0)
    tilt_deg: float = Field(0.0, ge=-20, le=20)
    vibration: VibrationSpec | None = None


class ScenarioSpec(Spec):
    name: str
    description: str = ""
    seed: int = 0
    sensor: str = "vlp16"
    rate_hz: float = Field(10.0, ge=5.0, le=20.0)
    frames: int = Field(300, ge=1)
    sweep_motion: bool = Field(True, description="things and the robot move during a sweep (else once per frame)")
    extent: tuple[float, float, float, float] = (-10.0, 10.0, -10.0, 10.0)
    ground: GroundSpec = Field(default_factory=GroundSpec)
    walls: list[WallSpec] = Field(default_factory=list)
    things: list[ThingSpec] = Field(default_factory=list)
    people: list[PersonSpec] = Field(default_factory=list)
    robot: RobotSpec = Field(default_factory=RobotSpec)
    target_id: int
    keep_apart_m: float = Field(
        0.5,
        ge=0,
        le=1.5,
        description="people's centres stay this far apart, stepping aside (bodies do not pass through each other; "
        "0: they walk their paths regardless)",
    )
    give_way_m: float = Field(
        0.9,
        ge=0,
        le=2.0,
        description="people step aside to pass the robot's centre at least this far away (or back away from it, "
        "standing) where no thing is in the way (0: they walk their paths regardless)",
    )

    def dump(self) -> str:
        return yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False, default_flow_style=None, width=110)


def load_scenario(path: Path) -> ScenarioSpec:
    try:
        data = yaml.safe_load(Path(path).read_text())
        return ScenarioSpec.model_validate(data)
    except OSError as err:
        raise ConfigError(f"{path}: cannot read scenario: {err.strerror or err}") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML: {err}") from None
    except ValidationError as err:
        e = err.errors()[0]
        raise ConfigError(f"{path}: {'.'.join(map(str, e['loc']))}: {e['msg']}") from None


def walk_path(p: PersonSpec | RobotSpec) -> WalkPath:
    n = len(p.path)
    speeds = p.speeds or [1.0] * max(n - 1, 0)
    pauses = p.pauses or [0.0] * n
    if len(speeds) != max(n - 1, 0) or len(pauses) != n:
        raise ConfigError(
            f"a path of {n} points needs {max(n - 1, 0)} speeds and {n} pauses, got {len(speeds)} and {len(pauses)}"
        )
    return WalkPath(np.asarray(p.path, float), speeds, pauses, getattr(p, "start_s", 0.0))


def build(spec: ScenarioSpec) -> tuple[World, Robot]:
    g = spec.ground
    ground = Ground(slope=tuple(g.slope), waves=[tuple(w) for w in g.waves], reflectivity=g.reflectivity)
    world = World(ground=ground, extent=tuple(spec.extent))
    for k, w in enumerate(spec.walls):
        (x0, y0), (x1, y1) = w.start, w.end
        yaw = float(np.arctan2(y1 - y0, x1 - x0))
        mesh = wall(float(np.hypot(x1 - x0, y1 - y0)), w.height_m, w.thickness_m, w.reflectivity)
        z = float(min(ground.z(x0, y0), ground.z(x1, y1))) - 0.05
        world.things.append(Thing(1000 + k, "wall", mesh.transformed(pose(x=x0, y=y0, z=z, yaw=yaw)), yaw))
    for k, t in enumerate(spec.things):
        if t.kind not in PROPS:
            raise ConfigError(f"unknown thing kind {t.kind!r}; known: {', '.join(PROPS)}")
        mesh = PROPS[t.kind](np.random.default_rng(t.seed))
        placed = mesh.transformed(pose(x=t.x, y=t.y, z=float(ground.z(t.x, t.y)), yaw=t.yaw))
        world.things.append(Thing(1000 + len(spec.walls) + k, t.kind, placed, t.yaw))
    ids = [p.id for p in spec.people]
    if spec.target_id not in ids:
        raise ConfigError(f"target_id {spec.target_id} is not among the people's ids {ids}")
    for p in spec.people:
        body = Body(p.height_m, p.build, p.shirt, p.trousers, p.skin, p.carry)
        world.people.append(Person(p.id, body, walk_path(p), target=p.id == spec.target_id))
    keep_apart([p.path for p in world.people], spec.frames / spec.rate_hz + 1.0, spec.keep_apart_m)
    r = spec.robot
    v = r.vibration
    kw = {
        "mount": Mount(r.mount_height_m, r.tilt_deg),
        "vibration": Vibration(v.roll_deg, v.pitch_deg, v.bounce_m, v.freq_hz) if v else None,
    }
    if r.mode == "static":
        robot = StaticRobot(ground, *r.start, **kw)
    elif r.mode == "path":
        robot = PathRobot(ground, walk_path(r), **kw)
    else:
        target = next(p for p in world.people if p.target)
        robot = TrailingRobot(
            ground,
            target.path,
            start=r.start[:2],
            distance_m=r.trail_distance_m,
            duration_s=spec.frames / spec.rate_hz,
            **kw,
        )
    if spec.give_way_m > 0 and world.people:
        paths, until_s = [p.path for p in world.people], spec.frames / spec.rate_hz + 1.0
        world.give_way = GiveWay(paths, robot, until_s, spec.give_way_m, world.footprints(), apart_m=spec.keep_apart_m)
    return world, robot
