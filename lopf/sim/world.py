"""A world: uneven ground, static things and walking people, cast into two raycasting scenes — the static one
built once, the people re-posed for every chunk of a sweep."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lopf.sim.meshes import Mesh, Scene, merge
from lopf.sim.people import GiveWay, Person
from lopf.sim.props import CLASS_CODE


@dataclass
class Ground:
    """z = slope · (x, y) + Σ amplitude · sin(k · (x, y) + phase): tilted, gently uneven ground."""

    slope: tuple[float, float] = (0.0, 0.0)
    waves: list[tuple[float, float, float, float]] = field(default_factory=list)  # (amplitude, kx, ky, phase)
    reflectivity: float = 25.0

    def z(self, x, y) -> np.ndarray:
        x, y = np.asarray(x, float), np.asarray(y, float)
        z = self.slope[0] * x + self.slope[1] * y
        for a, kx, ky, ph in self.waves:
            z = z + a * np.sin(kx * x + ky * y + ph)
        return z

    def gradient(self, x: float, y: float, h: float = 0.05) -> tuple[float, float]:
        return (
            (float(self.z(x + h, y)) - float(self.z(x - h, y))) / (2 * h),
            (float(self.z(x, y + h)) - float(self.z(x, y - h))) / (2 * h),
        )

    def mesh(self, extent: tuple[float, float, float, float], step: float = 0.5) -> Mesh:
        x0, x1, y0, y1 = extent
        xs = np.arange(x0, x1 + step / 2, step)
        ys = np.arange(y0, y1 + step / 2, step)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        v = np.stack([gx, gy, self.z(gx, gy)], -1).reshape(-1, 3)
        nx, ny = len(xs), len(ys)
        i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
        a = (i * ny + j).reshape(-1)
        b, c, d = a + ny, a + 1, a + ny + 1
        tris = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]).astype(np.int32)
        return Mesh(v, tris, np.full(len(tris), self.reflectivity))


@dataclass
class Thing:
    """A static object placed in the world, with its ground-truth box (centre, size, yaw)."""

    instance: int
    cls: str
    mesh: Mesh  # in the world
    yaw: float


def oriented_box(vertices: np.ndarray, yaw: float, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray, float]:
    """The box around vertices whose x axis points along yaw: (centre, size, yaw)."""
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.stack(
        [c * vertices[:, 0] + s * vertices[:, 1], -s * vertices[:, 0] + c * vertices[:, 1], vertices[:, 2]], 1
    )
    lo, hi = local.min(0) - margin, local.max(0) + margin
    mid = (lo + hi) / 2
    center = np.array([c * mid[0] - s * mid[1], s * mid[0] + c * mid[1], mid[2]])
    return center, hi - lo, yaw


@dataclass
class World:
    ground: Ground
    extent: tuple[float, float, float, float]  # x0, x1, y0, y1 of the ground
    things: list[Thing] = field(default_factory=list)
    people: list[Person] = field(default_factory=list)
    give_way: GiveWay | None = None  # people stepping aside for the robot
    _static: Scene | None = None

    @property
    def static_scene(self) -> Scene:
        if self._static is None:
            meshes = [self.ground.mesh(self.extent)] + [t.mesh for t in self.things]
            self._static = Scene(
                meshes,
                [0] + [t.instance for t in self.things],
                [CLASS_CODE["ground"]] + [CLASS_CODE[t.cls] for t in self.things],
            )
        return self._static

    def people_at(self, times: np.ndarray) -> list[tuple[Scene, dict]]:
        """Per time: (Scene of the people then, {id: (mesh vertices in the world, heading)})."""
        shift = self.give_way.offsets(times) if self.give_way is not None else [None] * len(self.people)
        posed = [p.posed(times, self.ground.z, d) for p, d in zip(self.people, shift, strict=True)]
        out = []
        for k in range(len(np.atleast_1d(times))):
            meshes = [posed[j][k][0] for j in range(len(self.people))]
            bodies = {p.id: (posed[j][k][0].vertices, posed[j][k][1]) for j, p in enumerate(self.people)}
            out.append((Scene(meshes, [p.id for p in self.people], [CLASS_CODE["person"]] * len(self.people)), bodies))
        return out

    def footprints(self, below_m: float = 1.2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The things' footprints on the ground, of their parts lower than `below_m` above it (a canopy overhead
        is no obstacle): centres (M, 2), half sizes (M, 2), yaws (M,)."""
        centres, halves, yaws = [], [], []
        for t in self.things:
            v = t.mesh.vertices
            low = v[v[:, 2] - self.ground.z(v[:, 0], v[:, 1]) < below_m]
            if len(low) == 0:
                continue
            centre, size, yaw = oriented_box(low, t.yaw)
            centres.append(centre[:2])
            halves.append(size[:2] / 2)
            yaws.append(yaw)
        return np.reshape(centres, (-1, 2)), np.reshape(halves, (-1, 2)), np.asarray(yaws, float)

    def merged_static(self) -> Mesh:
        return merge([self.ground.mesh(self.extent)] + [t.mesh for t in self.things])
