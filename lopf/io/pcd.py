"""PCD files (PCL's format): ascii, binary and binary_compressed; any field set; read and write.

Real files lie in their headers (WIDTH 0 / HEIGHT 0 beside POINTS 14673): POINTS wins when present, and the
body must hold what it promises.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from lopf.errors import SourceError
from lopf.io.base import read_bytes

_TYPES = {
    ("F", 4): "f4",
    ("F", 8): "f8",
    ("U", 1): "u1",
    ("U", 2): "u2",
    ("U", 4): "u4",
    ("U", 8): "u8",
    ("I", 1): "i1",
    ("I", 2): "i2",
    ("I", 4): "i4",
    ("I", 8): "i8",
}


def read_pcd(path: str | Path) -> np.ndarray:
    """The file's points as a structured array with the file's own field names."""
    path = Path(path)
    raw = read_bytes(path)
    header, body_start = _parse_header(path, raw)
    dtype, n = header["dtype"], header["points"]
    body = memoryview(raw)[body_start:]
    kind = header["data"]
    if kind == "ascii":
        return _read_ascii(path, bytes(body), dtype, n)
    if kind == "binary":
        need = n * dtype.itemsize
        if len(body) < need:
            raise SourceError(f"{path}: header promises {n} points ({need} bytes) but only {len(body)} bytes follow")
        return np.frombuffer(body[:need], dtype=dtype).copy()
    if kind == "binary_compressed":
        return _read_compressed(path, body, dtype, n)
    raise SourceError(f"{path}: unknown DATA kind {kind!r} (ascii, binary or binary_compressed)")


def write_pcd(path: str | Path, points: np.ndarray, viewpoint: str = "0 0 0 1 0 0 0") -> None:
    """Write a binary PCD with one field per scalar field of `points` (sub-arrays keep their COUNT)."""
    names, sizes, types, counts = [], [], [], []
    for name in points.dtype.names:
        sub = points.dtype[name]
        base = sub.base if sub.shape else sub
        code = {"f": "F", "u": "U", "i": "I", "b": "U"}[base.kind]
        names.append(name)
        sizes.append(str(base.itemsize))
        types.append(code)
        counts.append(str(int(np.prod(sub.shape)) if sub.shape else 1))
    n = len(points)
    header = (
        f"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {' '.join(names)}\n"
        f"SIZE {' '.join(sizes)}\nTYPE {' '.join(types)}\nCOUNT {' '.join(counts)}\n"
        f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT {viewpoint}\nPOINTS {n}\nDATA binary\n"
    )
    packed = np.ascontiguousarray(points).astype(_packed(points.dtype))
    Path(path).write_bytes(header.encode() + packed.tobytes())


def _packed(dtype: np.dtype) -> np.dtype:
    return np.dtype([(n, dtype[n].newbyteorder("<")) for n in dtype.names])


def _parse_header(path: Path, raw: bytes) -> tuple[dict, int]:
    fields: dict[str, list[str]] = {}
    pos = 0
    while True:
        end = raw.find(b"\n", pos)
        if end < 0:
            raise SourceError(f"{path}: not a PCD file: no DATA line in the header")
        line = raw[pos:end].decode("ascii", errors="replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        fields[key.upper()] = values
        if key.upper() == "DATA":
            break
        if pos > 65536 or len(fields) > 32:
            raise SourceError(f"{path}: not a PCD file (no DATA line in its first 64 KiB)")
    try:
        names = fields["FIELDS"]
        sizes = [int(s) for s in fields["SIZE"]]
        types = [t.upper() for t in fields["TYPE"]]
        counts = [int(c) for c in fields.get("COUNT", ["1"] * len(names))]
        width = int(fields.get("WIDTH", ["0"])[0])
        height = int(fields.get("HEIGHT", ["1"])[0])
        n = int(fields["POINTS"][0]) if "POINTS" in fields else width * height
        data = fields["DATA"][0].lower()
    except (KeyError, IndexError, ValueError) as err:
        raise SourceError(f"{path}: PCD header is incomplete or malformed ({err})") from None
    if not (len(names) == len(sizes) == len(types) == len(counts)):
        raise SourceError(
            f"{path}: PCD header lists {len(names)} FIELDS but {len(sizes)} SIZE, "
            f"{len(types)} TYPE and {len(counts)} COUNT entries"
        )
    if n < 0:
        raise SourceError(f"{path}: PCD header says POINTS {n}")
    dtype = []
    for i, (name, size, typ, count) in enumerate(zip(names, sizes, types, counts, strict=True)):
        code = _TYPES.get((typ, size))
        if code is None:
            raise SourceError(f"{path}: field {name!r} has TYPE {typ} SIZE {size}, which PCD does not define")
        unique = name if name not in [d[0] for d in dtype] else f"{name}_{i}"
        dtype.append((unique, "<" + code, (count,)) if count > 1 else (unique, "<" + code))
    return {"dtype": np.dtype(dtype), "points": n, "data": data, "counts": counts}, pos


def _read_ascii(path: Path, body: bytes, dtype: np.dtype, n: int) -> np.ndarray:
    lines = [ln for ln in body.decode("ascii", errors="replace").splitlines() if ln.strip()]
    if len(lines) < n:
        raise SourceError(f"{path}: header promises {n} points but the ascii body has {len(lines)} lines")
    width = sum(int(np.prod(dtype[name].shape or (1,))) for name in dtype.names)
    try:
        values = (
            np.array([ln.split() for ln in lines[:n]], dtype=np.float64).reshape(n, width)
            if n
            else np.zeros((0, width))
        )
    except ValueError:
        raise SourceError(f"{path}: ascii body does not hold {width} numbers on each of its {n} lines") from None
    out = np.empty(n, dtype=dtype)
    col = 0
    for name in dtype.names:
        k = int(np.prod(dtype[name].shape or (1,)))
        out[name] = values[:, col : col + k].reshape(out[name].shape)
        col += k
    return out


def _read_compressed(path: Path, body: memoryview, dtype: np.dtype, n: int) -> np.ndarray:
    if len(body) < 8:
        raise SourceError(f"{path}: binary_compressed body is cut short ({len(body)} bytes)")
    comp_size, raw_size = struct.unpack_from("<II", body, 0)
    if raw_size != n * dtype.itemsize:
        raise SourceError(
            f"{path}: header promises {n} points ({n * dtype.itemsize} bytes) but the compressed "
            f"block holds {raw_size} bytes"
        )
    if len(body) - 8 < comp_size:
        raise SourceError(f"{path}: compressed block of {comp_size} bytes is cut short at {len(body) - 8}")
    try:
        plain = lzf_decompress(bytes(body[8 : 8 + comp_size]), raw_size)
    except ValueError as err:
        raise SourceError(f"{path}: corrupt compressed data: {err}") from None
    out = np.empty(n, dtype=dtype)
    offset = 0
    for name in dtype.names:  # binary_compressed stores each field's values contiguously
        field_dtype = dtype[name]
        size = field_dtype.itemsize * n
        out[name] = np.frombuffer(
            plain, dtype=field_dtype.base, count=n * int(np.prod(field_dtype.shape or (1,))), offset=offset
        ).reshape(out[name].shape)
        offset += size
    return out


def lzf_decompress(data: bytes, out_len: int) -> bytes:
    """LZF (liblzf) decompression, as PCL uses for binary_compressed."""
    out = bytearray(out_len)
    i = o = 0
    n = len(data)
    while i < n:
        ctrl = data[i]
        i += 1
        if ctrl < 32:  # a literal run of ctrl + 1 bytes
            length = ctrl + 1
            if i + length > n or o + length > out_len:
                raise ValueError(f"literal run overruns at input byte {i}")
            out[o : o + length] = data[i : i + length]
            i += length
            o += length
            continue
        length = ctrl >> 5
        if length == 7:
            if i >= n:
                raise ValueError("back reference cut short")
            length += data[i]
            i += 1
        if i >= n:
            raise ValueError("back reference cut short")
        ref = o - ((ctrl & 0x1F) << 8) - data[i] - 1
        i += 1
        length += 2
        if ref < 0 or o + length > out_len:
            raise ValueError(f"back reference out of range at input byte {i}")
        if ref + length <= o:
            out[o : o + length] = out[ref : ref + length]
        else:  # overlapping: the pattern of period o - ref repeats
            period = out[ref:o]
            reps = -(-length // len(period))
            out[o : o + length] = (period * reps)[:length]
        o += length
    if o != out_len:
        raise ValueError(f"decompressed to {o} bytes, expected {out_len}")
    return bytes(out)
