"""Single-frame point files: PCD, PLY, .npy, KITTI .bin (float32×4), nuScenes .pcd.bin (float32×5).

`read_frame_file(path)` returns the file's points as a structured array with the file's own field names;
`lopf.points.standardize` maps them to lopf's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lopf.errors import SourceError
from lopf.io.base import read_bytes
from lopf.io.pcd import read_pcd

_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


def frame_format(path: Path) -> str | None:
    """The frame-file format of a path by its name: pcd, ply, npy, kitti-bin, nuscenes-bin, or None."""
    name = path.name.lower()
    if name.endswith(".pcd.bin"):
        return "nuscenes-bin"
    return {".pcd": "pcd", ".ply": "ply", ".npy": "npy", ".bin": "kitti-bin"}.get(path.suffix.lower())


FRAME_FORMATS = ("pcd", "ply", "npy", "kitti-bin", "nuscenes-bin")


def read_frame_file(path: str | Path, fmt: str | None = None) -> np.ndarray:
    path = Path(path)
    fmt = fmt or frame_format(path)
    if fmt == "pcd":
        return read_pcd(path)
    if fmt == "ply":
        return read_ply(path)
    if fmt == "npy":
        return read_npy(path)
    if fmt == "kitti-bin":
        return read_float_bin(path, ("x", "y", "z", "intensity"))
    if fmt == "nuscenes-bin":
        return read_float_bin(path, ("x", "y", "z", "intensity", "ring"))
    raise SourceError(f"{path}: not a point file lopf reads ({', '.join(FRAME_FORMATS)})")


def read_float_bin(path: Path, fields: tuple[str, ...]) -> np.ndarray:
    """Raw little-endian float32 records, one per point (KITTI: x y z reflectance; nuScenes: + ring)."""
    data = read_bytes(path)
    width = 4 * len(fields)
    if len(data) % width:
        raise SourceError(
            f"{path}: {len(data)} bytes is not a whole number of {len(fields)}×float32 points "
            f"({width} bytes each); is this the right format?"
        )
    values = np.frombuffer(data, dtype="<f4").reshape(-1, len(fields))
    out = np.empty(len(values), dtype=[(f, "<f4") for f in fields])
    for i, f in enumerate(fields):
        out[f] = values[:, i]
    if "ring" in fields:
        out = _with_ring_as_int(out)
    return out


def _with_ring_as_int(arr: np.ndarray) -> np.ndarray:
    dtype = [(n, "<u2" if n == "ring" else arr.dtype[n]) for n in arr.dtype.names]
    return arr.astype(dtype)


def read_npy(path: Path) -> np.ndarray:
    """An (N, 3) or (N, 4) float array (x y z [intensity]), or a structured array with x y z fields."""
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as err:
        raise SourceError(f"{path}: not a readable .npy array ({err})") from None
    if arr.dtype.names:
        return arr.reshape(-1)
    if arr.ndim != 2 or arr.shape[1] not in (3, 4) or arr.dtype.kind != "f":
        raise SourceError(f"{path}: expected an N×3 or N×4 float array, got shape {arr.shape} of {arr.dtype}")
    names = ("x", "y", "z", "intensity")[: arr.shape[1]]
    out = np.empty(len(arr), dtype=[(n, arr.dtype) for n in names])
    for i, n in enumerate(names):
        out[n] = arr[:, i]
    return out


def read_ply(path: Path) -> np.ndarray:
    """The vertex element of an ascii or binary (little/big endian) PLY, all its scalar properties."""
    data = read_bytes(path)
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise SourceError(f"{path}: not a PLY file (no 'ply' magic or no end_header)")
    body_start = data.index(b"\n", end) + 1
    fmt, elements = None, []
    for line in data[:end].decode("ascii", errors="replace").splitlines()[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            if words[1] == "list":
                elements[-1][2].append(("list", words[-1]))
            elif words[1] in _PLY_TYPES:
                elements[-1][2].append((words[2], _PLY_TYPES[words[1]]))
            else:
                raise SourceError(f"{path}: unknown PLY property type {words[1]!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise SourceError(f"{path}: unknown PLY format {fmt!r}")
    order = "<" if fmt == "binary_little_endian" else ">"
    offset = 0
    for name, count, props in elements:
        if any(p[0] == "list" for p in props):
            if name == "vertex":
                raise SourceError(f"{path}: PLY vertex element has list properties, which lopf does not read")
            break  # faces and the like come after the vertices in practice; stop here
        if fmt == "ascii":
            if name == "vertex":
                return _ply_ascii(path, data[body_start:], count, props)
            raise SourceError(f"{path}: ascii PLY with element {name!r} before the vertices is not supported")
        dtype = np.dtype([(p, order + t) for p, t in props])
        if name == "vertex":
            need = count * dtype.itemsize
            if len(data) - body_start - offset < need:
                raise SourceError(
                    f"{path}: header promises {count} vertices ({need} bytes) but only "
                    f"{len(data) - body_start - offset} bytes follow"
                )
            return np.frombuffer(data, dtype=dtype, count=count, offset=body_start + offset).copy()
        offset += count * dtype.itemsize
    raise SourceError(f"{path}: PLY file has no vertex element")


def _ply_ascii(path: Path, body: bytes, count: int, props: list) -> np.ndarray:
    rows = body.decode("ascii", errors="replace").split("\n")[:count]
    try:
        values = np.array([r.split()[: len(props)] for r in rows], dtype=np.float64).reshape(count, len(props))
    except ValueError:
        raise SourceError(f"{path}: ascii PLY body does not hold {len(props)} numbers on {count} lines") from None
    out = np.empty(count, dtype=[(p, t) for p, t in props])
    for i, (p, _) in enumerate(props):
        out[p] = values[:, i]
    return out
