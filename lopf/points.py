"""Point arrays: one (N,) numpy structured array per frame, x y z always, the common fields by one name.

Every reader hands its raw fields to `standardize`, so the rest of lopf sees `x y z` (float32), `intensity`
(float32), `ring` (uint16) and `t` (float32 seconds from the frame's stamp, never negative) whatever the
recording called them. Other fields (an instance id, the return type...) pass through unchanged, and every
filter applies one mask to the whole array, so no parallel field is ever left misaligned.
"""

from __future__ import annotations

import numpy as np

XYZ = ("x", "y", "z")
STANDARD_FIELDS = {
    "x": np.float32,
    "y": np.float32,
    "z": np.float32,
    "intensity": np.float32,
    "ring": np.uint16,
    "t": np.float32,
}

# Names other tools use for the standard fields, in order of preference.
ALIASES = {
    "intensity": ("intensity", "reflectivity", "i", "intensities", "remission", "reflectance", "signal"),
    "ring": ("ring", "channel", "laser_number", "laser_id", "ring_index", "line", "beam"),
    "t": ("t", "time", "timestamp", "time_stamp", "offset_time", "timeoffset", "time_offset"),
}


def make_points(xyz: np.ndarray, intensity=None, ring=None, t=None, **extra: np.ndarray) -> np.ndarray:
    """Build a standard point array from columns; None leaves a field out."""
    xyz = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
    cols = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "intensity": intensity, "ring": ring, "t": t}
    cols.update(extra)
    cols = {k: np.asarray(v) for k, v in cols.items() if v is not None}
    dtype = [(k, STANDARD_FIELDS.get(k, v.dtype)) for k, v in cols.items()]
    out = np.empty(len(xyz), dtype=dtype)
    for k, v in cols.items():
        out[k] = v
    return out


def empty_points() -> np.ndarray:
    return make_points(np.zeros((0, 3), np.float32))


def xyz(points: np.ndarray) -> np.ndarray:
    """(N, 3) float32 coordinates, a copy."""
    return np.stack([points["x"], points["y"], points["z"]], axis=1).astype(np.float32, copy=False)


def finite_mask(points: np.ndarray, fields=XYZ) -> np.ndarray:
    """True where every one of `fields` is finite."""
    mask = np.ones(len(points), dtype=bool)
    for f in fields:
        mask &= np.isfinite(points[f])
    return mask


def standardize(raw: np.ndarray, stamp_ns: int | None = None) -> tuple[np.ndarray, int | None]:
    """Map a structured array with any field names to the standard one; drop points with non-finite x/y/z.

    Per-point times come as seconds relative to the stamp (ROS velodyne), absolute seconds (Hesai), or
    integer nanoseconds (Ouster, Livox). They become `t` in seconds from the earliest point, and the returned
    stamp moves to that point, so `stamp_ns + t` is the time of each point. Returns (points, stamp_ns).
    """
    names = {n.lower(): n for n in raw.dtype.names or ()}
    missing = [a for a in XYZ if a not in names]
    if missing:
        raise ValueError(f"no {'/'.join(missing)} field (fields: {', '.join(raw.dtype.names or ()) or 'none'})")
    keep = finite_mask(raw, [names[a] for a in XYZ])
    if not keep.all():  # index field by field: copying the whole record would copy its padding too
        keep = np.flatnonzero(keep)
    else:
        keep = slice(None)
    cols = {a: raw[names[a]][keep] for a in XYZ}
    taken = {names[a] for a in XYZ}
    for std, aliases in ALIASES.items():
        for alias in aliases:
            if alias in names and names[alias] not in taken and raw.dtype[names[alias]].shape == ():
                cols[std] = raw[names[alias]][keep]
                taken.add(names[alias])
                break
    if "t" in cols:
        cols["t"], stamp_ns = _relative_times(cols["t"], stamp_ns)
    for name in raw.dtype.names:
        if name not in taken and name != "_" and name.lower() not in STANDARD_FIELDS:
            cols[name] = raw[name][keep]
    out = np.empty(len(cols["x"]), dtype=[(k, STANDARD_FIELDS.get(k, v.dtype), v.shape[1:]) for k, v in cols.items()])
    for k, v in cols.items():
        out[k] = v
    return out, stamp_ns


def _relative_times(t: np.ndarray, stamp_ns: int | None) -> tuple[np.ndarray, int | None]:
    """(seconds from the earliest point, the stamp of that point or the given stamp when it is unknown)."""
    if len(t) == 0:
        return t.astype(np.float32), stamp_ns
    if np.issubdtype(t.dtype, np.integer):  # nanoseconds
        base_ns = int(t.min())
        rel = (t - base_ns).astype(np.float64) * 1e-9
        absolute = base_ns > 10**17
    else:  # seconds
        base = float(t.min())
        rel = t.astype(np.float64) - base
        base_ns, absolute = int(round(base * 1e9)), base > 1e5
    if absolute:
        return rel.astype(np.float32), base_ns
    return rel.astype(np.float32), None if stamp_ns is None else stamp_ns + base_ns
