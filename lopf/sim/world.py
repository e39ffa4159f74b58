"""A world of static meshes and moving actors, cast into an open3d RaycastingScene at any time.

Geometry id k of the scene is `self.reflectivity[k]` bright; actor boxes give the ground truth of each frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def box_mesh(size, center):
    import open3d as o3d

    m = o3d.geometry.TriangleMesh.create_box(*size)
    m.translate(np.asarray(center, float) - np.asarray(size, float) / 2)
    return m


@dataclass
class Actor:
    """Something that moves along waypoints at a constant speed, looping."""

    id: int
    cls: str
    size: tuple[float, float, float]  # length, width, height
    waypoints: np.ndarray  # (K, 2) ground positions, looped
    speed_mps: float
    reflectivity: float = 40.0
    target: bool = False

    def position(self, t_s: float) -> tuple[np.ndarray, float]:
        """(xy, heading) at time t."""
        pts = np.vstack([self.waypoints, self.waypoints[:1]])
        seg = np.diff(pts, axis=0)
        lengths = np.linalg.norm(seg, axis=1)
        s = (t_s * self.speed_mps) % lengths.sum()
        k = int(np.searchsorted(np.cumsum(lengths), s, side="right"))
        k = min(k, len(seg) - 1)
        f = (s - (np.cumsum(lengths)[k] - lengths[k])) / max(lengths[k], 1e-9)
        return pts[k] + f * seg[k], float(np.arctan2(seg[k, 1], seg[k, 0]))

    def mesh(self, t_s: float, ground_z: float):
        import open3d as o3d

        xy, heading = self.position(t_s)
        l, w, h = self.size
        if self.cls == "person":  # a body and a head
            body = o3d.geometry.TriangleMesh.create_cylinder(radius=w / 2, height=h * 0.85, resolution=16)
            body.translate([0, 0, h * 0.425])
            head = o3d.geometry.TriangleMesh.create_sphere(radius=h * 0.065, resolution=10)
            head.translate([0, 0, h * 0.92])
            m = body + head
        else:
            m = box_mesh(self.size, (0, 0, h / 2))
        m.rotate(m.get_rotation_matrix_from_xyz((0, 0, heading)), center=(0, 0, 0))
        m.translate([xy[0], xy[1], ground_z])
        return m

    def box(self, t_s: float, ground_z: float) -> tuple[np.ndarray, np.ndarray, float]:
        """(centre, size, yaw) of the actor's box in the world."""
        xy, heading = self.position(t_s)
        return np.array([xy[0], xy[1], ground_z + self.size[2] / 2]), np.asarray(self.size, float), heading


@dataclass
class World:
    static: list = field(default_factory=list)  # (legacy open3d mesh, reflectivity)
    actors: list[Actor] = field(default_factory=list)
    ground_z: float = 0.0

    def scene(self, t_s: float):
        """(RaycastingScene of the world at time t, reflectivity per geometry id)."""
        import open3d as o3d

        scene = o3d.t.geometry.RaycastingScene()
        refl = []
        for mesh, r in self.static:
            scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
            refl.append(r)
        for a in self.actors:
            scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(a.mesh(t_s, self.ground_z)))
            refl.append(a.reflectivity)
        return scene, np.asarray(refl, dtype=np.float64)


def demo_room() -> World:
    """A 10 m × 8 m room with furniture, a person walking a loop (the target) and one crossing it."""
    w = World(ground_z=0.0)
    w.static.append((box_mesh((10.0, 8.0, 0.02), (0, 0, -0.01)), 20.0))  # floor
    for size, center in (
        ((10.0, 0.2, 2.6), (0, 4.1, 1.3)),
        ((10.0, 0.2, 2.6), (0, -4.1, 1.3)),
        ((0.2, 8.4, 2.6), (5.1, 0, 1.3)),
        ((0.2, 8.4, 2.6), (-5.1, 0, 1.3)),
    ):
        w.static.append((box_mesh(size, center), 60.0))  # walls
    for size, center in (
        ((1.2, 0.6, 0.75), (3.5, 2.8, 0.375)),
        ((0.5, 0.5, 1.0), (-3.0, -2.5, 0.5)),
        ((0.3, 0.3, 2.6), (2.0, -1.5, 1.3)),
        ((0.8, 2.0, 1.8), (-4.4, 1.5, 0.9)),
    ):
        w.static.append((box_mesh(size, center), 35.0))  # table, box, pillar, shelf
    loop = np.array([[2.0, 0.0], [3.5, 1.5], [1.0, 2.8], [-2.0, 2.0], [-3.0, -1.0], [0.5, -2.5]])
    w.actors.append(Actor(id=1, cls="person", size=(0.35, 0.45, 1.75), waypoints=loop, speed_mps=1.0, target=True))
    w.actors.append(
        Actor(
            id=2,
            cls="person",
            size=(0.3, 0.4, 1.65),
            waypoints=np.array([[-4, -3.5], [4, 3.2]]),
            speed_mps=0.8,
            reflectivity=25.0,
        )
    )
    return w
