"""Sources of frames behind one registry: `open_source(path)` guesses the kind from the path, or is told.

Kinds: `folder` (a folder of frame files, or one file), `bag` (ROS 1 / ROS 2), `pcap` (Velodyne packets),
`sim` (a simulated scenario: `sim:NAME[:SEED]` or a scenario YAML); a frame-file format (pcd, ply, npy,
kitti-bin, nuscenes-bin) names a folder of that format.
"""

from __future__ import annotations

from importlib import import_module
from pathlib import Path

from lopf.config import SourceConfig
from lopf.errors import SourceError
from lopf.io.base import Source
from lopf.io.frame_files import FRAME_FORMATS, frame_format

# name -> "module:class", imported only when used
SOURCES = {
    "folder": "lopf.io.folder:FolderSource",
    "bag": "lopf.io.bag:BagSource",
    "pcap": "lopf.io.pcap:PcapSource",
    "sim": "lopf.io.sim_source:SimSource",
}
KINDS = (*SOURCES, *FRAME_FORMATS)

__all__ = ["KINDS", "SOURCES", "Source", "guess_kind", "open_source"]


def guess_kind(path: Path) -> str:
    """The source kind a path looks like."""
    if str(path).startswith("sim:"):
        return "sim"
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "bag"
        return "folder"
    suffix = path.suffix.lower()
    if suffix in (".bag", ".db3", ".mcap"):
        return "bag"
    if suffix in (".pcap", ".pcapng", ".cap"):
        return "pcap"
    if frame_format(path) is not None:
        return "folder"
    if not path.exists():
        raise SourceError(f"{path}: no such file or folder")
    raise SourceError(f"{path}: cannot tell what kind of recording this is; name it with --format ({', '.join(KINDS)})")


def source_class(kind: str) -> type[Source]:
    module, name = SOURCES[kind].split(":")
    return getattr(import_module(module), name)


def open_source(
    path: str | Path, topic: str | None = None, kind: str | None = None, config: SourceConfig | None = None
) -> Source:
    """Open a recording. `kind` overrides the guess; `topic` picks a bag's topic."""
    from lopf.sensors import get_sensor

    path = Path(path)
    config = config or SourceConfig()
    kind = kind or guess_kind(path)
    if kind not in KINDS:
        raise SourceError(f"unknown source format {kind!r}; known: {', '.join(KINDS)}")
    if kind == "sim":
        return source_class("sim")(path)
    if not path.exists():
        raise SourceError(f"{path}: no such file or folder")
    if topic is not None and kind != "bag":
        raise SourceError(f"{path}: --topic applies to bags, and this is a {kind} source")
    sensor = get_sensor(config.sensor, packets=True)
    if kind == "bag":
        return source_class("bag")(path, topic=topic, sensor=sensor, return_mode=config.return_mode)
    if kind == "pcap":
        return source_class("pcap")(
            path,
            sensor=sensor,
            return_mode=config.return_mode,
            data_port=config.data_port,
            position_port=config.position_port,
        )
    fmt = kind if kind in FRAME_FORMATS else None
    return source_class("folder")(path, rate_hz=config.rate_hz, fmt=fmt)
