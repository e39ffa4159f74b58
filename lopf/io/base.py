"""The protocol every source follows: iterate frames in order, tell what it is, count what it skipped."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from pathlib import Path

from lopf.errors import SourceError
from lopf.types import Frame


class Source(ABC):
    """A recording (or stream) of frames. Frames carry `index`, their 0-based position in the source's order."""

    kind: str = ""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.skipped: dict[str, int] = {}  # what was skipped and why, e.g. {"foreign packets": 3}

    @abstractmethod
    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        """Frames with start <= index < stop, in order."""

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    def __len__(self) -> int:
        n = self.n_frames
        if n is None:
            raise TypeError(f"{self.kind} source does not know its length before reading")
        return n

    @property
    def n_frames(self) -> int | None:
        """Number of frames when known without decoding them all."""
        return None

    def describe(self) -> dict:
        """What `lopf info` shows: kind, path, frames, and whatever the source knows (topics, fields, sensor)."""
        return {"kind": self.kind, "path": str(self.path), "n_frames": self.n_frames}

    def count_skip(self, reason: str, n: int = 1) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + n

    def close(self) -> None:  # noqa: B027 - most sources hold nothing open
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_bytes(path: Path) -> bytes:
    try:
        return Path(path).read_bytes()
    except IsADirectoryError:
        raise SourceError(f"{path}: is a folder, not a file") from None
    except OSError as err:
        raise SourceError(f"{path}: cannot read: {err.strerror or err}") from None
