"""sensor_msgs/PointCloud2 <-> point arrays, for any field layout (offsets, padding, organised clouds)."""

from __future__ import annotations

import numpy as np

# sensor_msgs/PointField datatypes
_DATATYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
_CODES = {np.dtype(v).str[1:]: k for k, v in _DATATYPES.items()}


def cloud_to_array(msg) -> np.ndarray:
    """The message's points as a structured array with its own field names. Raises ValueError if malformed."""
    order = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in msg.fields:
        code = _DATATYPES.get(int(f.datatype))
        if code is None:
            raise ValueError(f"field {f.name!r} has unknown datatype {f.datatype}")
        if not f.name or f.name in names:
            continue  # unnamed padding or a repeated name
        count = max(int(f.count), 1)
        names.append(f.name)
        formats.append((order + code, (count,)) if count > 1 else order + code)
        offsets.append(int(f.offset))
    step = int(msg.point_step)
    if step <= 0 or any(o + np.dtype(f).itemsize > step for o, f in zip(offsets, formats, strict=True)):
        raise ValueError(f"fields do not fit in point_step {step}")
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    width, height, row_step = int(msg.width), int(msg.height), int(msg.row_step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if width * height == 0:
        return np.zeros(0, dtype=dtype)
    if row_step < width * step or len(data) < (height - 1) * row_step + width * step:
        raise ValueError(
            f"data holds {len(data)} bytes, less than {height} rows × {width} points of "
            f"{step} bytes (row_step {row_step})"
        )
    if height == 1 or row_step == width * step:
        return data[: height * width * step].view(dtype)  # a view: standardize copies what it keeps
    rows = np.lib.stride_tricks.as_strided(data, shape=(height, width * step), strides=(row_step, 1))
    return np.ascontiguousarray(rows).reshape(-1).view(dtype)


def array_to_cloud_fields(points: np.ndarray):
    """(fields [(name, offset, datatype, count)], point_step, bytes) of a structured array, packed little-endian."""
    fields, offset, packed = [], 0, []
    for name in points.dtype.names:
        sub = points.dtype[name]
        base = sub.base if sub.shape else sub
        count = int(np.prod(sub.shape)) if sub.shape else 1
        code = base.newbyteorder("<").str[1:]
        if code not in _CODES:
            base = np.dtype("<f8") if base.kind == "f" else np.dtype("<i4")
            code = base.str[1:]
        fields.append((name, offset, _CODES[code], count))
        packed.append((name, base.newbyteorder("<"), sub.shape) if sub.shape else (name, base.newbyteorder("<")))
        offset += base.itemsize * count
    data = np.ascontiguousarray(points.astype(np.dtype(packed)))
    return fields, offset, data.tobytes()
