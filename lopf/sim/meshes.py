"""Triangle meshes in numpy (primitives, rigid transforms, merging) and the raycasting scene built from them.

Primitives are made once as unit templates and scaled, so a body of a dozen parts is re-posed with a few
matrix products per sweep chunk, not rebuilt.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np


@dataclass
class Mesh:
    vertices: np.ndarray  # (V, 3) float64
    triangles: np.ndarray  # (T, 3) int32
    reflectivity: np.ndarray  # (T,) 0-255 per triangle

    def transformed(self, T: np.ndarray) -> Mesh:
        return Mesh(self.vertices @ T[:3, :3].T + T[:3, 3], self.triangles, self.reflectivity)

    def scaled(self, s) -> Mesh:
        return Mesh(self.vertices * np.asarray(s, float), self.triangles, self.reflectivity)

    def painted(self, reflectivity: float) -> Mesh:
        return Mesh(self.vertices, self.triangles, np.full(len(self.triangles), float(reflectivity)))


def merge(meshes: list[Mesh]) -> Mesh:
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return Mesh(
        np.concatenate([m.vertices for m in meshes]),
        np.concatenate([m.triangles + o for m, o in zip(meshes, offsets, strict=True)]).astype(np.int32),
        np.concatenate([m.reflectivity for m in meshes]),
    )


@cache
def _unit_cylinder(res: int) -> tuple[np.ndarray, np.ndarray]:
    """Radius 1, from z = 0 to z = 1, closed."""
    a = np.linspace(0, 2 * np.pi, res, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a)], 1)
    v = np.vstack([np.c_[ring, np.zeros(res)], np.c_[ring, np.ones(res)], [[0, 0, 0], [0, 0, 1]]])
    i = np.arange(res)
    j = (i + 1) % res
    side = np.vstack([np.c_[i, j, j + res], np.c_[i, j + res, i + res]])
    caps = np.vstack([np.c_[np.full(res, 2 * res), j, i], np.c_[np.full(res, 2 * res + 1), i + res, j + res]])
    return v, np.vstack([side, caps]).astype(np.int32)


@cache
def _unit_sphere(res: int) -> tuple[np.ndarray, np.ndarray]:
    """Radius 1 about the origin (a UV sphere)."""
    lat = np.linspace(0, np.pi, res + 1)[1:-1]
    lon = np.linspace(0, 2 * np.pi, 2 * res, endpoint=False)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    body = np.stack([np.sin(la) * np.cos(lo), np.sin(la) * np.sin(lo), np.cos(la)], -1).reshape(-1, 3)
    v = np.vstack([[[0, 0, 1]], body, [[0, 0, -1]]])
    n_lon, n_lat = len(lon), len(lat)
    tris = []
    for k in range(n_lon):
        k2 = (k + 1) % n_lon
        tris.append([0, 1 + k, 1 + k2])
        tris.append([len(v) - 1, 1 + (n_lat - 1) * n_lon + k2, 1 + (n_lat - 1) * n_lon + k])
    for r in range(n_lat - 1):
        for k in range(n_lon):
            k2 = (k + 1) % n_lon
            a, b = 1 + r * n_lon + k, 1 + r * n_lon + k2
            c, d = a + n_lon, b + n_lon
            tris += [[a, c, b], [b, c, d]]
    return v, np.asarray(tris, np.int32)


@cache
def _unit_box() -> tuple[np.ndarray, np.ndarray]:
    """1 × 1 × 1 about the origin."""
    v = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)], float)
    t = [
        [0, 1, 3],
        [0, 3, 2],
        [4, 6, 7],
        [4, 7, 5],
        [0, 4, 5],
        [0, 5, 1],
        [2, 3, 7],
        [2, 7, 6],
        [0, 2, 6],
        [0, 6, 4],
        [1, 5, 7],
        [1, 7, 3],
    ]
    return v, np.asarray(t, np.int32)


def _mesh(template, reflectivity: float) -> Mesh:
    v, t = template
    return Mesh(v.copy(), t, np.full(len(t), float(reflectivity)))


def cylinder(radius, height: float, reflectivity: float, res: int = 10) -> Mesh:
    """Axis z, base at z = 0. `radius` may be (rx, ry) for an elliptic cylinder."""
    rx, ry = (radius, radius) if np.isscalar(radius) else radius
    return _mesh(_unit_cylinder(res), reflectivity).scaled((rx, ry, height))


def ellipsoid(radii, reflectivity: float, res: int = 6) -> Mesh:
    return _mesh(_unit_sphere(res), reflectivity).scaled(radii)


def box(size, reflectivity: float) -> Mesh:
    """Centred on the origin."""
    return _mesh(_unit_box(), reflectivity).scaled(size)


def pose(x=0.0, y=0.0, z=0.0, yaw=0.0, pitch=0.0, roll=0.0) -> np.ndarray:
    """4 × 4 transform: rotate by roll (x), then pitch (y), then yaw (z); then translate."""
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    T = np.eye(4)
    T[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    T[:3, 3] = x, y, z
    return T


class Scene:
    """One raycasting geometry of merged meshes; each triangle knows its instance id, class code and
    reflectivity."""

    def __init__(self, meshes: list[Mesh], instances: list[int], classes: list[int]):
        import open3d as o3d

        self.scene = o3d.t.geometry.RaycastingScene()
        n_tri = [len(m.triangles) for m in meshes]
        # per triangle, with one entry more for rays that hit nothing
        self.instances = np.concatenate([np.repeat(np.asarray(instances, np.uint32), n_tri), [0]]).astype(np.uint32)
        self.classes = np.concatenate([np.repeat(np.asarray(classes, np.uint8), n_tri), [0]]).astype(np.uint8)
        self.reflectivity = np.concatenate([m.reflectivity for m in meshes] + [np.zeros(1)])
        if meshes:
            merged = merge(meshes)
            tm = o3d.t.geometry.TriangleMesh()
            tm.vertex.positions = o3d.core.Tensor(merged.vertices.astype(np.float32))
            tm.triangle.indices = o3d.core.Tensor(merged.triangles)
            self.scene.add_triangles(tm)

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> dict[str, np.ndarray]:
        """Per ray: range (inf for no hit), instance, class, reflectivity and |cos| of the incidence angle."""
        import open3d as o3d

        rays = np.concatenate([origins, directions], axis=1).astype(np.float32)
        hit = self.scene.cast_rays(o3d.core.Tensor(rays))
        t = hit["t_hit"].numpy().astype(np.float64)
        ok = np.isfinite(t)
        tri = np.where(ok, hit["primitive_ids"].numpy().astype(np.int64), -1)
        cos = np.abs(np.sum(hit["primitive_normals"].numpy() * directions, axis=1))
        return {
            "range": t,
            "instance": self.instances[tri],
            "class": self.classes[tri],
            "reflectivity": self.reflectivity[tri],
            "cos": np.where(ok, cos, 0.0),
        }
