"""Static things of indoor and outdoor worlds, each a mesh in its own frame (x along its length, base at z = 0).

`PROPS[kind](rng)` makes one of a kind with random proportions; the person-like kinds (pole, tree trunk, coat
rack, signpost, bin) are the ones that fool detectors, and are made to be in the sizes people are.
"""

from __future__ import annotations

import numpy as np

from lopf.sim.meshes import Mesh, box, cylinder, ellipsoid, merge, pose

# class codes of the `class` point field and of labels; 0 is the ground
CLASSES = (
    "ground",
    "person",
    "wall",
    "door",
    "shelf",
    "table",
    "chair",
    "box",
    "pillar",
    "coat_rack",
    "tree",
    "pole",
    "signpost",
    "bin",
    "bush",
    "bench",
    "car",
    "bike",
)
CLASS_CODE = {name: i for i, name in enumerate(CLASSES)}


def shelf(rng) -> Mesh:
    w, d, h = rng.uniform(0.8, 2.0), rng.uniform(0.3, 0.6), rng.uniform(1.2, 2.2)
    r = rng.uniform(25, 60)
    parts = [box((w, 0.03, h), r).transformed(pose(y=d / 2, z=h / 2))]  # back panel
    for sx in (-1, 1):
        parts.append(box((0.03, d, h), r).transformed(pose(x=sx * w / 2, z=h / 2)))
    for z in np.linspace(0.05, h - 0.02, int(rng.integers(3, 6))):
        parts.append(box((w, d, 0.03), r).transformed(pose(z=z)))
        if rng.random() < 0.6:  # things on the shelf
            parts.append(
                box((w * rng.uniform(0.3, 0.9), d * 0.8, rng.uniform(0.1, 0.3)), rng.uniform(20, 70)).transformed(
                    pose(z=z + 0.1)
                )
            )
    return merge(parts)


def table(rng) -> Mesh:
    w, d, h = rng.uniform(0.8, 1.8), rng.uniform(0.6, 1.0), rng.uniform(0.7, 0.78)
    r = rng.uniform(20, 60)
    parts = [box((w, d, 0.04), r).transformed(pose(z=h - 0.02))]
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(cylinder(0.025, h - 0.04, r).transformed(pose(x=sx * (w / 2 - 0.06), y=sy * (d / 2 - 0.06))))
    return merge(parts)


def chair(rng) -> Mesh:
    s, h = rng.uniform(0.4, 0.5), rng.uniform(0.42, 0.48)
    r = rng.uniform(15, 50)
    parts = [
        box((s, s, 0.05), r).transformed(pose(z=h)),
        box((0.04, s, 0.45), r).transformed(pose(x=-s / 2, z=h + 0.25)),
    ]
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(cylinder(0.015, h, r).transformed(pose(x=sx * (s / 2 - 0.03), y=sy * (s / 2 - 0.03))))
    return merge(parts)


def crate(rng) -> Mesh:
    size = rng.uniform([0.3, 0.3, 0.25], [1.0, 0.8, 1.0])
    return box(size, rng.uniform(20, 70)).transformed(pose(z=size[2] / 2))


def pillar(rng) -> Mesh:
    h = rng.uniform(2.5, 3.5)
    if rng.random() < 0.5:
        return cylinder(rng.uniform(0.15, 0.35), h, rng.uniform(40, 70), res=16)
    w = rng.uniform(0.3, 0.6)
    return box((w, w, h), rng.uniform(40, 70)).transformed(pose(z=h / 2))


def door(rng) -> Mesh:
    """An open door leaf, hinged at x = 0."""
    w, h, a = rng.uniform(0.8, 1.0), 2.05, rng.uniform(0.3, 1.5)
    return box((w, 0.04, h), rng.uniform(30, 70)).transformed(pose(yaw=a) @ pose(x=w / 2, z=h / 2))


def coat_rack(rng) -> Mesh:
    h = rng.uniform(1.6, 1.85)
    r = rng.uniform(15, 40)
    parts = [cylinder(0.025, h, r), cylinder(0.25, 0.03, r, res=12)]
    for _ in range(int(rng.integers(1, 4))):  # coats hanging on it: person-wide, person-tall
        a = rng.uniform(0, 2 * np.pi)
        parts.append(
            ellipsoid((0.12, 0.22, 0.45), rng.uniform(10, 50)).transformed(
                pose(x=0.12 * np.cos(a), y=0.12 * np.sin(a), z=h - 0.5, yaw=a)
            )
        )
    return merge(parts)


def tree(rng) -> Mesh:
    trunk_r = rng.uniform(0.1, 0.35)
    crown_z = rng.uniform(1.8, 2.8)
    h = rng.uniform(crown_z + 2.0, 7.5)
    r = rng.uniform(20, 45)
    parts = [cylinder(trunk_r, crown_z + 0.5, r, res=14)]
    for _ in range(int(rng.integers(2, 5))):
        c = rng.uniform([-0.8, -0.8, crown_z + 0.8], [0.8, 0.8, h - 1.0])
        parts.append(ellipsoid(rng.uniform(0.8, 1.8, 3), rng.uniform(20, 50)).transformed(pose(*c)))
    return merge(parts)


def pole(rng) -> Mesh:
    return cylinder(rng.uniform(0.04, 0.15), rng.uniform(1.2, 5.0), rng.uniform(20, 80), res=12)


def signpost(rng) -> Mesh:
    h = rng.uniform(2.0, 3.0)
    w = rng.uniform(0.4, 0.9)
    plate = box((0.03, w, rng.uniform(0.3, 0.7)), rng.uniform(150, 250))  # retroreflective sign
    return merge([cylinder(0.04, h, 40.0), plate.transformed(pose(x=0.05, z=h - 0.4))])


def bin_(rng) -> Mesh:
    h = rng.uniform(0.7, 1.1)
    if rng.random() < 0.5:
        return cylinder(rng.uniform(0.2, 0.35), h, rng.uniform(15, 50), res=16)
    w = rng.uniform(0.4, 0.7)
    return box((w, w * 0.9, h), rng.uniform(15, 50)).transformed(pose(z=h / 2))


def bush(rng) -> Mesh:
    parts = []
    for _ in range(int(rng.integers(2, 6))):
        c = rng.uniform([-0.6, -0.6, 0.3], [0.6, 0.6, 0.8])
        parts.append(ellipsoid(rng.uniform(0.3, 0.7, 3), rng.uniform(20, 45)).transformed(pose(*c)))
    return merge(parts)


def bench(rng) -> Mesh:
    w = rng.uniform(1.2, 2.0)
    r = rng.uniform(20, 50)
    parts = [
        box((w, 0.45, 0.05), r).transformed(pose(z=0.45)),
        box((w, 0.05, 0.4), r).transformed(pose(y=0.22, z=0.75)),
    ]
    for sx in (-1, 1):
        parts.append(box((0.06, 0.45, 0.45), r).transformed(pose(x=sx * (w / 2 - 0.1), z=0.225)))
    return merge(parts)


def car(rng) -> Mesh:
    l, w = rng.uniform(3.8, 5.0), rng.uniform(1.7, 1.9)
    r = rng.uniform(10, 70)
    parts = [
        box((l, w, 0.75), r).transformed(pose(z=0.65)),
        box((l * 0.55, w * 0.92, 0.55), r * 0.5).transformed(pose(x=-0.1 * l, z=1.28)),
    ]
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(
                cylinder(0.32, 0.22, 8.0, res=12).transformed(
                    pose(x=sx * l * 0.33, y=sy * (w / 2 - 0.11), z=0.32, roll=np.pi / 2) @ pose(z=-0.11)
                )
            )
    return merge(parts)


def bike(rng) -> Mesh:
    r = rng.uniform(20, 60)
    parts = []
    for sx in (-0.52, 0.52):
        parts.append(cylinder(0.34, 0.04, 12.0, res=14).transformed(pose(x=sx, z=0.34, roll=np.pi / 2) @ pose(z=-0.02)))
    parts += [
        box((1.0, 0.04, 0.04), r).transformed(pose(z=0.55)),
        box((0.04, 0.04, 0.5), r).transformed(pose(x=-0.2, z=0.6, pitch=-0.3)),
        box((0.04, 0.5, 0.04), r).transformed(pose(x=0.45, z=0.95)),
        box((0.25, 0.1, 0.05), 15.0).transformed(pose(x=-0.25, z=0.88)),
    ]
    return merge(parts)


def wall(length: float, height: float, thickness: float, reflectivity: float) -> Mesh:
    """A wall along x from 0 to length."""
    return box((length, thickness, height), reflectivity).transformed(pose(x=length / 2, z=height / 2))


PROPS = {
    "shelf": shelf,
    "table": table,
    "chair": chair,
    "box": crate,
    "pillar": pillar,
    "door": door,
    "coat_rack": coat_rack,
    "tree": tree,
    "pole": pole,
    "signpost": signpost,
    "bin": bin_,
    "bush": bush,
    "bench": bench,
    "car": car,
    "bike": bike,
}
