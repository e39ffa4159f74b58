"""A simulated scenario as a source: frames made on the fly, with their ground truth at hand.

Paths: `sim:NAME` or `sim:NAME:SEED` (a scenario of the suite), or a scenario YAML file with `--format sim`.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from lopf.errors import SourceError
from lopf.io.base import Source
from lopf.io.labels import Labels, label_frame
from lopf.types import Frame


def parse_sim_path(path: str) -> tuple[str, int]:
    parts = str(path).split(":")
    if parts[0] != "sim" or len(parts) not in (2, 3) or not parts[1]:
        raise SourceError(f"{path}: a simulated source is sim:NAME or sim:NAME:SEED")
    try:
        return parts[1], int(parts[2]) if len(parts) == 3 else 0
    except ValueError:
        raise SourceError(f"{path}: the seed {parts[2]!r} is not an integer") from None


class SimSource(Source):
    kind = "sim"

    def __init__(self, path: Path | str, frames: int | None = None, spec=None):
        from lopf.sim.scenario import load_scenario
        from lopf.sim.simulator import Simulation
        from lopf.sim.suite import make_scenario

        super().__init__(Path(str(path)))
        if spec is None:
            if str(path).startswith("sim:"):
                spec = make_scenario(*parse_sim_path(str(path)), frames=frames)
            else:
                spec = load_scenario(Path(path))
        self.spec = spec
        self.sim = Simulation(spec)
        self.ground_truth = Labels(self.path, "lopf", {})  # filled as frames are made

    @property
    def n_frames(self) -> int:
        return self.spec.frames

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        stop = self.spec.frames if stop is None else min(stop, self.spec.frames)
        for i in range(start, stop):
            frame, label = self.sim.frame(i)
            self.ground_truth.frames[i] = label_frame(label)
            yield frame

    def describe(self) -> dict:
        info = super().describe()
        info.update(
            scenario=self.spec.name,
            seed=self.spec.seed,
            sensor=self.spec.sensor,
            people=len(self.spec.people),
            target_id=self.spec.target_id,
        )
        return info
