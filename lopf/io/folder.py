"""A folder of frame files (or one file): sorted by name, stamped from the names when they are time stamps."""

from __future__ import annotations

import logging
import re
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

from lopf.errors import SourceError
from lopf.io.base import Source
from lopf.io.frame_files import FRAME_FORMATS, frame_format, read_frame_file
from lopf.points import standardize
from lopf.types import Frame

log = logging.getLogger(__name__)


class FolderSource(Source):
    kind = "folder"

    def __init__(self, path: Path, rate_hz: float = 10.0, fmt: str | None = None):
        super().__init__(path)
        if not self.path.exists():
            raise SourceError(f"{self.path}: no such file or folder")
        if self.path.is_file():
            files = [self.path]
            fmt = fmt or frame_format(self.path)
            if fmt is None:
                raise SourceError(f"{self.path}: not a point file lopf reads ({', '.join(FRAME_FORMATS)})")
        else:
            files, fmt = _frame_files(self.path, fmt)
        self.files, self.fmt = files, fmt
        self.stamps_ns, self.stamps_from = stamps_for(files, rate_hz)

    @property
    def n_frames(self) -> int:
        return len(self.files)

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        stop = len(self.files) if stop is None else min(stop, len(self.files))
        for i in range(start, stop):
            path = self.files[i]
            raw = read_frame_file(path, self.fmt)
            try:
                points, stamp_ns = standardize(raw, self.stamps_ns[i])
            except ValueError as err:
                raise SourceError(f"{path}: {err}") from None
            yield Frame(points=points, stamp_ns=stamp_ns, index=i, name=path.name)

    def describe(self) -> dict:
        info = super().describe()
        first = read_frame_file(self.files[0], self.fmt)
        info.update(
            format=self.fmt,
            fields=list(first.dtype.names),
            stamps=self.stamps_from,
            first_file=self.files[0].name,
            last_file=self.files[-1].name,
        )
        return info


def _frame_files(folder: Path, fmt: str | None) -> tuple[list[Path], str]:
    found = [(p, frame_format(p)) for p in folder.iterdir() if p.is_file()]
    found = [(p, f) for p, f in found if f is not None and (fmt is None or f == fmt)]
    if not found:
        wanted = fmt or ", ".join(FRAME_FORMATS)
        raise SourceError(f"{folder}: no point files ({wanted}) in this folder")
    formats = Counter(f for _, f in found)
    if len(formats) > 1:
        listing = ", ".join(f"{n} {f}" for f, n in formats.most_common())
        raise SourceError(f"{folder}: holds point files of several formats ({listing}); pick one with --format")
    return sorted((p for p, _ in found), key=natural_key), next(iter(formats))


def natural_key(path: Path) -> list:
    """Sort key by name with digit runs compared as numbers (frame2 before frame10)."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def stamp_from_name(name: str) -> int | None:
    """The time stamp a file name carries (s, ms, µs or ns by its digits; or seconds with a fraction), in ns."""
    stem = name.split(".pcd.bin")[0] if name.endswith(".pcd.bin") else Path(name).stem
    runs = re.findall(r"\d+(?:\.\d+)?", stem)
    if not runs:
        return None
    run = runs[-1]
    whole, _, frac = run.partition(".")
    if frac:
        return int(whole) * 10**9 + int(frac.ljust(9, "0")[:9]) if len(whole) >= 9 else None
    digits = len(whole)
    for lo, scale in ((18, 1), (15, 10**3), (12, 10**6), (9, 10**9)):
        if digits >= lo:
            return int(whole) * scale
    return None


def stamps_for(files: list[Path], rate_hz: float) -> tuple[list[int], str]:
    """Stamps from the names when every name has one and they increase; else index / rate."""
    stamps = [stamp_from_name(p.name) for p in files]
    if all(s is not None for s in stamps) and all(b > a for a, b in zip(stamps, stamps[1:], strict=False)):
        return stamps, "file names"
    if any(s is not None for s in stamps):
        log.warning("%s: file names carry no increasing time stamps; using %.3g Hz", files[0].parent, rate_hz)
    period_ns = 1e9 / rate_hz
    return [int(round(i * period_ns)) for i in range(len(files))], f"{rate_hz:g} Hz"
