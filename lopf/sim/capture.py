"""Record a simulated world as a real sensor would: a pcap of Velodyne packets, plus labels.jsonl."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from lopf.io.pcap import write_pcap
from lopf.sensors import Sensor
from lopf.sim.lidar import SpinningLidar
from lopf.sim.world import World

CHUNK_BLOCKS = 96  # the world is re-posed every 96 blocks (8 packets, about 10 ms for a VLP-16)


def record_capture(
    world: World,
    sensor: Sensor,
    out_pcap: Path,
    out_labels: Path,
    duration_s: float,
    rate_hz: float = 10.0,
    mount_height_m: float = 0.9,
    start_ns: int = 1_700_000_000 * 10**9,
    seed: int = 0,
) -> int:
    """Write the packets of `duration_s` of a fixed sensor and one label line per rotation; returns rotations."""
    lidar = SpinningLidar(sensor, rate_hz=rate_hz, range_noise_m=0.01, seed=seed)
    pose = np.eye(4)
    pose[2, 3] = world.ground_z + mount_height_m
    n_rot = int(duration_s * rate_hz)
    total = -(-n_rot * lidar.blocks_per_rotation // CHUNK_BLOCKS) * CHUNK_BLOCKS
    datagrams = []
    for first in range(0, total, CHUNK_BLOCKS):
        scene, refl = world.scene(first * sensor.block_duration_us * 1e-6)
        for stamp_ns, payload in lidar.packets(scene, pose, first, CHUNK_BLOCKS, refl, start_ns):
            datagrams.append((stamp_ns, 2368, payload))
    write_pcap(out_pcap, datagrams)
    n_frames = total // lidar.blocks_per_rotation + (total % lidar.blocks_per_rotation > 0)
    with out_labels.open("w") as f:
        for k in range(n_frames):
            f.write(json.dumps(label_record(world, k, start_ns, rate_hz, pose)) + "\n")
    return n_frames


def label_record(world: World, frame: int, start_ns: int, rate_hz: float, pose: np.ndarray) -> dict:
    """The labels.jsonl line of rotation `frame`: boxes at mid-rotation, in the sensor frame."""
    t = (frame + 0.5) / rate_hz
    inv = np.linalg.inv(pose)
    yaw_sensor = np.arctan2(pose[1, 0], pose[0, 0])
    objects = []
    for a in world.actors:
        center, size, yaw = a.box(t, world.ground_z)
        c = inv[:3, :3] @ center + inv[:3, 3]
        objects.append(
            {
                "id": a.id,
                "class": a.cls,
                "center": [round(float(v), 4) for v in c],
                "size": [float(v) for v in size],
                "yaw": round(float(yaw - yaw_sensor), 4),
                "num_points": None,
                "target": a.target,
            }
        )
    return {
        "frame": frame,
        "stamp_ns": start_ns + int(round(frame / rate_hz * 1e9)),
        "sensor_pose": pose.round(6).tolist(),
        "objects": objects,
    }
