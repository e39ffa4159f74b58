"""A spinning LiDAR cast into an open3d RaycastingScene, firing by firing, as Velodyne data packets.

Each data block fires at the time its place in the packet stream says; its azimuth follows from the spin rate,
so the packets carry the timing and geometry of the real sensor and decode like a real capture.
"""

from __future__ import annotations

import numpy as np

from lopf.io.velodyne import STRONGEST, encode_packets
from lopf.sensors import Sensor


class SpinningLidar:
    def __init__(self, sensor: Sensor, rate_hz: float = 10.0, range_noise_m: float = 0.0, seed: int = 0):
        if not 5.0 <= rate_hz <= 20.0:
            raise ValueError(f"spin rate {rate_hz} Hz is outside the sensor's 5-20 Hz")
        self.sensor, self.rate_hz, self.noise = sensor, rate_hz, range_noise_m
        self.rng = np.random.default_rng(seed)
        laser = np.arange(32) % sensor.lasers_per_firing
        el = np.radians(np.asarray(sensor.elevations_deg))[laser]
        self._cos_el, self._sin_el = np.cos(el), np.sin(el)
        self._slot_us = sensor.slot_offsets_us()
        self._az_offset = np.radians(np.asarray(sensor.azimuth_offsets_deg))[laser]

    @property
    def blocks_per_rotation(self) -> int:
        return int(round(1e6 / (self.rate_hz * self.sensor.block_duration_us)))

    def block_times_us(self, first_block: int, n_blocks: int) -> np.ndarray:
        return (first_block + np.arange(n_blocks)) * self.sensor.block_duration_us

    def scan_blocks(
        self, scene, T_world_sensor: np.ndarray, first_block: int, n_blocks: int, reflectivity: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(block azimuths (B,) in 0.01°, distances (B, 32) in m with 0 for no return, intensities (B, 32)).

        `scene` is an open3d RaycastingScene in the world frame; `reflectivity[geometry_id]` is 0-255.
        """
        import open3d as o3d

        t_us = self.block_times_us(first_block, n_blocks)
        turns_per_us = self.rate_hz * 1e-6
        block_az = np.mod(t_us * turns_per_us * 360.0, 360.0)
        slot_az = np.radians(block_az)[:, None] + np.radians(self._slot_us * turns_per_us * 360.0) + self._az_offset
        # sensor frame: x = r cos(el) cos(az), y = -r cos(el) sin(az), z = r sin(el) (azimuth turns clockwise)
        d = np.stack(
            [
                self._cos_el * np.cos(slot_az),
                -self._cos_el * np.sin(slot_az),
                np.broadcast_to(self._sin_el, slot_az.shape),
            ],
            axis=-1,
        ).reshape(-1, 3)
        R, origin = T_world_sensor[:3, :3], T_world_sensor[:3, 3]
        rays = np.concatenate([np.broadcast_to(origin, d.shape), d @ R.T], axis=1).astype(np.float32)
        hit = scene.cast_rays(o3d.core.Tensor(rays))
        dist = hit["t_hit"].numpy().astype(np.float64)
        gid = hit["geometry_ids"].numpy()
        ok = np.isfinite(dist) & (dist <= self.sensor.max_range_m) & (dist > 0.3)
        if self.noise > 0:
            dist = dist + self.rng.normal(0.0, self.noise, dist.shape)
        dist = np.where(ok, dist, 0.0).reshape(n_blocks, 32)
        refl = np.where(ok, reflectivity[np.minimum(gid, len(reflectivity) - 1)], 0).reshape(n_blocks, 32)
        return block_az * 100.0, dist, refl

    def packets(
        self,
        scene,
        T_world_sensor: np.ndarray,
        first_block: int,
        n_blocks: int,
        reflectivity: np.ndarray,
        start_ns: int = 0,
    ) -> list[tuple[int, bytes]]:
        """(stamp_ns, payload) of the data packets covering blocks [first_block, first_block + n_blocks)."""
        if first_block % 12 or n_blocks % 12:
            raise ValueError("packets hold 12 blocks: first_block and n_blocks must be multiples of 12")
        az, dist, refl = self.scan_blocks(scene, T_world_sensor, first_block, n_blocks, reflectivity)
        t_us = self.block_times_us(first_block, n_blocks)[::12]
        payloads = encode_packets(self.sensor, az, dist, refl, np.round(t_us).astype(np.int64), STRONGEST)
        return [(start_ns + int(round(t * 1e3)), p) for t, p in zip(t_us, payloads, strict=True)]
