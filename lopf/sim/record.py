"""Writing a simulated scenario to disk: its frames (PCD folder, ROS 1 or ROS 2 bag, or a Velodyne pcap),
`labels.jsonl` and the resolved `scenario.yaml`. The same scenario and seed write the same bytes."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path

from lopf.errors import LopfError
from lopf.io.pcap import write_pcap
from lopf.io.writers import write_frames
from lopf.sim.scenario import ScenarioSpec
from lopf.sim.simulator import EPOCH_NS, Simulation
from lopf.types import Frame

FORMATS = ("pcd", "bag1", "bag2", "pcap")


def record(spec: ScenarioSpec, out: Path, fmt: str = "pcd", progress: Callable[[int], None] | None = None) -> Path:
    """Write the scenario under the folder `out` (new or empty); returns the recording's path."""
    if fmt not in FORMATS:
        raise LopfError(f"unknown output format {fmt!r}; known: {', '.join(FORMATS)}")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise LopfError(f"{out}: exists and is not an empty folder; lopf never overwrites (choose a new one)")
    sim = Simulation(spec)
    out.mkdir(parents=True, exist_ok=True)
    labels: list[dict] = []

    def frames() -> Iterator[Frame]:
        for frame, label in sim:
            labels.append(label)
            if progress:
                progress(1)
            yield frame

    if fmt == "pcd":
        target = out
        write_frames(frames(), out, "pcd")
    elif fmt == "pcap":
        target = out / f"{spec.name}.pcap"
        write_pcap(target, [(t, 2368, p) for t, p in packets(sim)])
        for _ in frames():  # labels of each turn
            pass
    else:
        target = out / (f"{spec.name}.bag" if fmt == "bag1" else spec.name)
        write_frames(frames(), target, fmt)
    with (out / "labels.jsonl").open("w") as f:
        for label in labels:
            f.write(json.dumps(label) + "\n")
    (out / "scenario.yaml").write_text(spec.dump())
    return target


def packets(sim: Simulation, batch: int = 24) -> Iterator[tuple[int, bytes]]:
    """The scenario's turns as a Velodyne data-packet stream (single return)."""
    lidar = sim.lidar
    if not sim.sensor.decodes_packets:
        raise LopfError(f"sensor {sim.sensor.name} has no packet format lopf writes; use --format pcd, bag1 or bag2")
    per_packet = 12 * sim.sensor.firings_per_block
    total = -(-int(lidar.rotation_columns(sim.spec.frames - 1)[-1] + 1) // per_packet)
    for first in range(0, total, batch):
        yield from lidar.packets(sim.world, sim.robot, first, min(batch, total - first), EPOCH_NS)
