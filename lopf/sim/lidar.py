"""A spinning LiDAR swept through a World: firing by firing, with the sensor and the people moving during the
sweep, range noise, dropouts, and intensity from reflectivity and incidence; as point clouds or as Velodyne
data packets.

Firing columns are numbered from time 0 (column g fires at g × period, azimuth 360° × rate × time), so a
sweep is the columns of one turn and a packet stream is the same columns in blocks. Work is cut into chunks:
each casts its columns from the sensor pose and against the people posed at the chunk's middle time. Points
are in the sensor frame of their own firing, as a real driver gives them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lopf.io.velodyne import STRONGEST, encode_packets
from lopf.points import make_points
from lopf.sensors import Sensor
from lopf.sim.world import World, oriented_box


@dataclass
class Firings:
    """Returns of columns (C) × lasers (L), flattened: range is NaN where nothing came back."""

    range_m: np.ndarray
    intensity: np.ndarray
    instance: np.ndarray
    cls: np.ndarray
    t_s: np.ndarray  # absolute firing time
    ring: np.ndarray
    dirs: np.ndarray  # (N, 3) in the sensor frame
    chunk_hits: list[np.ndarray]  # per chunk: returns per instance id
    chunk_poses: list[np.ndarray]  # per chunk: T_world_sensor
    chunk_bodies: list[dict]  # per chunk: person id -> (mesh vertices in the world, heading)


@dataclass
class Sweep:
    points: np.ndarray  # x y z intensity ring t instance class
    stamp_s: float  # time of the first firing
    T_world_sensor: np.ndarray  # at the stamp
    objects: list[dict]  # ground truth of labels.jsonl (centres in the sensor frame of when they were scanned)


class SpinningLidar:
    def __init__(
        self, sensor: Sensor, rate_hz: float = 10.0, seed: int = 0, chunk_s: float = 0.025, noise: bool = True
    ):
        if not 5.0 <= rate_hz <= 20.0:
            raise ValueError(f"spin rate {rate_hz} Hz is outside the sensor's 5-20 Hz")
        self.sensor, self.rate_hz, self.noise, self.seed = sensor, rate_hz, noise, seed
        self.period_s = sensor.firing_period_us(rate_hz) * 1e-6
        self.chunk_columns = max(1, int(round(chunk_s / self.period_s)))
        lasers = sensor.lasers_per_firing
        self._el = np.radians(np.asarray(sensor.elevations_deg))[:lasers]
        self._az_off = np.radians(np.asarray(sensor.azimuth_offsets_deg))[:lasers]
        self._laser_s = sensor.laser_offsets_us() * 1e-6
        self._ring = sensor.ring_of_laser()[:lasers]

    def rotation_columns(self, index: int) -> np.ndarray:
        """Column numbers of turn `index`: those whose azimuth lies in that turn."""
        per_turn = 1.0 / (self.rate_hz * self.period_s)
        return np.arange(int(np.ceil(index * per_turn)), int(np.ceil((index + 1) * per_turn)))

    def sweep(self, world: World, robot, index: int) -> Sweep:
        """Turn `index` as a point cloud with its labels."""
        f = self.fire(world, robot, self.rotation_columns(index), np.random.default_rng([self.seed, 0, index]))
        ok = np.isfinite(f.range_m)
        t_first = float(f.t_s[0])
        points = make_points(
            f.dirs[ok] * f.range_m[ok, None],
            intensity=f.intensity[ok],
            ring=f.ring[ok],
            t=(f.t_s[ok] - t_first).astype(np.float32),
            instance=f.instance[ok],
            **{"class": f.cls[ok]},
        )
        T0 = robot.T_world_sensor(t_first)
        return Sweep(points=points, stamp_s=t_first, T_world_sensor=T0, objects=self._labels(world, f, points))

    def packets(
        self, world: World, robot, first_packet: int, n_packets: int, start_ns: int = 0
    ) -> list[tuple[int, bytes]]:
        """(stamp_ns, payload) of Velodyne data packets, single return, from packet number `first_packet`."""
        s = self.sensor
        if not s.decodes_packets:
            raise ValueError(f"{s.name} packets are not a format lopf writes")
        per_packet = 12 * s.firings_per_block
        cols = np.arange(first_packet * per_packet, (first_packet + n_packets) * per_packet)
        f = self.fire(world, robot, cols, np.random.default_rng([self.seed, 1, first_packet]))
        dist = np.nan_to_num(f.range_m, nan=0.0).reshape(-1, 32)  # one block holds firings_per_block columns
        refl = f.intensity.reshape(-1, 32)
        block_t = f.t_s.reshape(-1, 32)[:, 0]
        azimuth = np.mod(block_t * self.rate_hz * 36000.0, 36000.0)
        stamps_us = np.round(block_t[::12] * 1e6).astype(np.int64)
        payloads = encode_packets(s, azimuth, dist, refl, stamps_us, STRONGEST)
        return [(start_ns + int(round(t * 1e9)), p) for t, p in zip(block_t[::12], payloads, strict=True)]

    def fire(self, world: World, robot, columns: np.ndarray, rng: np.random.Generator) -> Firings:
        """Cast the columns; `rng` draws the noise (seeded per sweep or packet batch, so any frame can be made
        alone and comes out the same)."""
        static = world.static_scene
        chunks = [columns[i : i + self.chunk_columns] for i in range(0, len(columns), self.chunk_columns)]
        t_mid = np.array([(c.mean() * self.period_s + self._laser_s.mean()) for c in chunks])
        people = world.people_at(t_mid)
        out, hits, poses = [], [], []
        for cols, tm, (scene, _) in zip(chunks, t_mid, people, strict=True):
            t = cols[:, None] * self.period_s + self._laser_s[None, :]
            az = 2 * np.pi * self.rate_hz * t + self._az_off
            cos_el = np.cos(self._el)
            d = np.stack(
                [cos_el * np.cos(az), -cos_el * np.sin(az), np.broadcast_to(np.sin(self._el), az.shape)], -1
            ).reshape(-1, 3)
            T = robot.T_world_sensor(float(tm))
            d_w = d @ T[:3, :3].T
            origin = np.broadcast_to(T[:3, 3], d_w.shape)
            a, b = static.cast(origin, d_w), scene.cast(origin, d_w)
            near = b["range"] < a["range"]
            hit = {k: np.where(near, b[k], a[k]) for k in a}
            r, intensity = self._measure(hit, rng)
            inst = hit["instance"]
            hits.append(np.bincount(inst[np.isfinite(r)].astype(np.int64), minlength=1))
            out.append((r, intensity, inst, hit["class"], t.reshape(-1), np.tile(self._ring, len(cols)), d))
            poses.append(T)
        cat = [np.concatenate(x) for x in zip(*out, strict=True)]
        return Firings(*cat, chunk_hits=hits, chunk_poses=poses, chunk_bodies=[b for _, b in people])

    def _measure(self, hit: dict, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Measured range (NaN: no return) and intensity of each ray's hit."""
        s = self.sensor
        r = hit["range"].copy()
        refl = hit["reflectivity"]
        ok = np.isfinite(r) & (r >= s.min_range_m) & (r <= s.max_range_m)
        intensity = refl * (0.35 + 0.65 * hit["cos"])
        if self.noise:
            r = r + rng.normal(0.0, s.range_noise_m, r.shape)
            # random losses, more for dark surfaces far away
            far = np.where(ok, r, 0.0) / s.max_range_m
            p_lost = s.dropout + 0.35 * far**2 * (1 - np.clip(refl, 0, 100) / 100)
            ok &= rng.random(r.shape) >= p_lost
            intensity = intensity + rng.normal(0.0, 1.5, r.shape)
        return np.where(ok, r, np.nan), np.clip(np.round(intensity), 0, 255).astype(np.float32)

    @property
    def box_margin_m(self) -> float:
        """Boxes are grown by this much, so that range noise does not put a thing's points outside its box."""
        return max(0.05, 4 * self.sensor.range_noise_m)

    def _labels(self, world: World, f: Firings, points: np.ndarray) -> list[dict]:
        """People (seen or not) and the things that were hit, each boxed where and when it was scanned: the box,
        yawed as the object, that holds the object's surface in the sensor frame of the chunk that saw most of
        it (a tilted sensor gets a box a little larger than the object)."""
        counts = np.bincount(points["instance"].astype(np.int64), minlength=1)
        wanted = [(p.id, "person", p.target, None) for p in world.people]
        wanted += [
            (th.instance, th.cls, False, (th.mesh.vertices, th.yaw))
            for th in world.things
            if th.instance < len(counts) and counts[th.instance] > 0
        ]
        out = []
        for inst, cls, target, static in wanted:
            per_chunk = [h[inst] if inst < len(h) else 0 for h in f.chunk_hits]
            k = int(np.argmax(per_chunk)) if max(per_chunk) > 0 else len(f.chunk_poses) // 2
            vertices, yaw = static if static is not None else f.chunk_bodies[k][inst]
            T = f.chunk_poses[k]
            rel_yaw = float(np.angle(np.exp(1j * (yaw - np.arctan2(T[1, 0], T[0, 0])))))
            center, size, _ = oriented_box((vertices - T[:3, 3]) @ T[:3, :3], rel_yaw, self.box_margin_m)
            out.append(
                {
                    "id": int(inst),
                    "class": cls,
                    "center": [round(float(v), 4) for v in center],
                    "size": [round(float(v), 4) for v in size],
                    "yaw": round(rel_yaw, 4),
                    "num_points": int(counts[inst]) if inst < len(counts) else 0,
                    "target": bool(target),
                }
            )
        return out
