"""Ground-truth boxes of several formats, all given as boxes in the sensor frame, matched to source frames.

Formats: lopf's own `labels.jsonl`; KITTI `label_2` + `calib`; OpenPCDet custom txt (`x y z dx dy dz heading
class`, one file per frame); L-CAS txt (`class cx cy cz minx miny minz maxx maxy maxz visibility`); and the
nuScenes boxes JSON (`instances[].bbox_3d_lidar = [x, y, z_centre, dx, dy, dz, yaw]`).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from lopf.errors import LabelError

log = logging.getLogger(__name__)

PERSON_NAMES = {"person", "pedestrian", "person_sitting", "human", "people", "walker"}


def normalize_class(raw: str) -> str:
    name = raw.strip().lower()
    return "person" if name in PERSON_NAMES or name.startswith("human.pedestrian") else name


@dataclass
class LabelBox:
    center_m: np.ndarray  # (3,) box centre, sensor frame
    size_m: np.ndarray  # (3,) length (along yaw), width, height
    yaw_rad: float
    cls: str  # "person" for every person class, else the format's class in lower case
    id: int = -1
    num_points: int | None = None
    target: bool = False
    raw_class: str = ""

    @property
    def is_person(self) -> bool:
        return self.cls == "person"

    def contains(self, xyz: np.ndarray) -> np.ndarray:
        """(N,) mask of the points (N, 3) inside the box."""
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        d = np.asarray(xyz, dtype=np.float64) - self.center_m
        local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=1)
        return np.all(np.abs(local) <= self.size_m / 2, axis=1)


@dataclass
class CameraView:
    """The part of a scan that a camera-labelled set labels: KITTI labels the objects its left colour camera sees,
    leaving out regions of the image marked DontCare, so whatever the LiDAR sees elsewhere (behind and beside the
    car) is unlabelled, not absent. A point is in view when it lies in front of the camera and projects into the
    image (its width taken as twice the principal point's column: the calibration does not give the image's size,
    and KITTI's images are centred on it within 1-2%), and not into a DontCare box."""

    velo_to_image: np.ndarray  # (3, 4): sensor-frame points to homogeneous pixels
    width_px: float
    dont_care_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # (K, 4) left, top, right, bottom

    def contains(self, xyz: np.ndarray) -> np.ndarray:
        """(N,) whether each point (N, 3) is in view."""
        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        h = np.c_[xyz, np.ones(len(xyz))] @ self.velo_to_image.T
        ahead = h[:, 2] > 0.1
        z = np.where(ahead, h[:, 2], 1.0)
        u, v = h[:, 0] / z, h[:, 1] / z
        out = ahead & (u >= 0) & (u < self.width_px)
        for left, top, right, bottom in self.dont_care_px:
            out &= ~((u >= left) & (u <= right) & (v >= top) & (v <= bottom))
        return out


@dataclass
class LabelFrame:
    frame: int
    objects: list[LabelBox] = field(default_factory=list)
    stamp_ns: int | None = None
    sensor_pose: np.ndarray | None = None  # T_world_sensor
    view: CameraView | None = None  # where the labels hold (None: everywhere the sensor sees)

    def in_view(self, xyz: np.ndarray) -> np.ndarray:
        """(N,) whether each point (N, 3) lies where the labels hold: a detection elsewhere is neither right nor
        wrong."""
        return np.ones(len(xyz), dtype=bool) if self.view is None else self.view.contains(xyz)


@dataclass
class Labels:
    path: Path
    format: str
    frames: dict[int, LabelFrame]
    unmatched: list[str] = field(default_factory=list)  # label entries that name no frame of the recording

    def get(self, frame: int) -> LabelFrame | None:
        return self.frames.get(frame)

    @property
    def n_objects(self) -> int:
        return sum(len(f.objects) for f in self.frames.values())


def read_labels(path: str | Path, frame_names: list[str], fmt: str | None = None) -> Labels:
    """Labels matched to a recording whose frames (in order) are called `frame_names`."""
    path = Path(path)
    if not path.exists():
        raise LabelError(f"{path}: no such label file or folder")
    fmt = fmt or guess_label_format(path)
    readers = {
        "lopf": _read_lopf,
        "nuscenes": _read_nuscenes,
        "kitti": _read_kitti,
        "openpcdet": _read_openpcdet,
        "lcas": _read_lcas,
    }
    if fmt not in readers:
        raise LabelError(f"{path}: unknown label format {fmt!r}; known: {', '.join(readers)}")
    labels = readers[fmt](path, frame_names)
    if not labels.frames:
        raise LabelError(
            f"{path}: no labelled frame matches the recording's frames "
            f"(e.g. {', '.join(frame_names[:3])}); unmatched: {', '.join(labels.unmatched[:3])}"
        )
    if labels.unmatched:
        log.warning(
            "%s: %d label entries match no frame of the recording (e.g. %s)",
            path,
            len(labels.unmatched),
            ", ".join(labels.unmatched[:3]),
        )
    return labels


def guess_label_format(path: Path) -> str:
    if path.is_file():
        if path.suffix == ".jsonl":
            return "lopf"
        if path.suffix == ".json":
            return "nuscenes"
        raise LabelError(f"{path}: cannot tell the label format of this file (.jsonl or .json)")
    if (path / "label_2").is_dir() or path.name == "label_2":
        return "kitti"
    if (path / "labels.jsonl").is_file():
        return "lopf"
    for txt in sorted(path.glob("*.txt")):
        for line in txt.read_text(errors="replace").splitlines():
            words = line.split()
            if not words:
                continue
            if len(words) == 15 and not _is_number(words[0]):
                return "kitti"
            if len(words) == 11 and not _is_number(words[0]):
                return "lcas"
            if len(words) == 8 and all(_is_number(w) for w in words[:7]):
                return "openpcdet"
            raise LabelError(f"{txt}: line {line!r} is neither KITTI, L-CAS nor OpenPCDet labels")
    raise LabelError(f"{path}: no label files (labels.jsonl, label_2/, or per-frame .txt) in this folder")


def _is_number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


def frame_stem(name: str) -> str:
    """A frame's name without its extensions: 000001.bin -> 000001, x.pcd.bin -> x."""
    return name.split(".")[0] if "." in name else name


def _match(files: list[Path], frame_names: list[str]) -> tuple[list[tuple[int, Path]], list[str]]:
    index = {frame_stem(n): i for i, n in enumerate(frame_names)}
    matched = [(index[frame_stem(f.name)], f) for f in files if frame_stem(f.name) in index]
    unmatched = [f.name for f in files if frame_stem(f.name) not in index]
    return matched, unmatched


def _read_lopf(path: Path, frame_names: list[str]) -> Labels:
    path = path / "labels.jsonl" if path.is_dir() else path
    frames, unmatched = {}, []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            lf = label_frame(json.loads(line))
        except (ValueError, KeyError, TypeError) as err:
            raise LabelError(f"{path}: line {lineno}: not a lopf label record ({type(err).__name__}: {err})") from None
        if not 0 <= lf.frame < len(frame_names):
            unmatched.append(f"frame {lf.frame}")
            continue
        frames[lf.frame] = lf
    return Labels(path, "lopf", frames, unmatched)


def label_frame(rec: dict) -> LabelFrame:
    """One labels.jsonl record as a LabelFrame."""
    objects = [
        LabelBox(
            center_m=np.asarray(o["center"], float),
            size_m=np.asarray(o["size"], float),
            yaw_rad=float(o.get("yaw", 0.0)),
            cls=normalize_class(o["class"]),
            id=int(o.get("id", -1)),
            num_points=o.get("num_points"),
            target=bool(o.get("target", False)),
            raw_class=o["class"],
        )
        for o in rec.get("objects", [])
    ]
    pose = np.asarray(rec["sensor_pose"], float).reshape(4, 4) if rec.get("sensor_pose") else None
    return LabelFrame(frame=int(rec["frame"]), objects=objects, stamp_ns=rec.get("stamp_ns"), sensor_pose=pose)


def _read_nuscenes(path: Path, frame_names: list[str]) -> Labels:
    try:
        doc = json.loads(path.read_text())
        records = doc if isinstance(doc, list) else [doc]
        frames, unmatched = {}, []
        for rec in records:
            name = Path(rec["lidar_path"]).name
            hits = [i for i, n in enumerate(frame_names) if frame_stem(n) == frame_stem(name)]
            if not hits:
                unmatched.append(name)
                continue
            objects = []
            for k, inst in enumerate(rec["instances"]):
                x, y, z, dx, dy, dz, yaw = (float(v) for v in inst["bbox_3d_lidar"][:7])
                objects.append(
                    LabelBox(
                        center_m=np.array([x, y, z]),
                        size_m=np.array([dx, dy, dz]),
                        yaw_rad=yaw,
                        cls=normalize_class(str(inst["category"])),
                        id=k,
                        num_points=inst.get("num_lidar_pts"),
                        raw_class=str(inst["category"]),
                    )
                )
            stamp = rec.get("timestamp")
            frames[hits[0]] = LabelFrame(
                frame=hits[0], objects=objects, stamp_ns=int(round(stamp * 1e9)) if stamp else None
            )
    except (ValueError, KeyError, TypeError) as err:
        raise LabelError(f"{path}: not a nuScenes boxes JSON ({type(err).__name__}: {err})") from None
    return Labels(path, "nuscenes", frames, unmatched)


def _per_frame_txt(folder: Path, frame_names: list[str], parse, fmt: str) -> Labels:
    matched, unmatched = _match(sorted(folder.glob("*.txt")), frame_names)
    frames = {}
    for i, f in matched:
        objects = []
        for lineno, line in enumerate(f.read_text(errors="replace").splitlines(), 1):
            if not line.strip():
                continue
            try:
                box = parse(line.split(), f)
            except (ValueError, IndexError) as err:
                raise LabelError(f"{f}: line {lineno}: not a {fmt} label ({err})") from None
            if box is not None:
                box.id = len(objects)
                objects.append(box)
        frames[i] = LabelFrame(frame=i, objects=objects)
    return Labels(folder, fmt, frames, unmatched)


def _read_openpcdet(path: Path, frame_names: list[str]) -> Labels:
    def parse(w, _):
        x, y, z, dx, dy, dz, heading = (float(v) for v in w[:7])
        return LabelBox(
            center_m=np.array([x, y, z]),
            size_m=np.array([dx, dy, dz]),
            yaw_rad=heading,
            cls=normalize_class(w[7]),
            raw_class=w[7],
        )

    return _per_frame_txt(path, frame_names, parse, "openpcdet")


def _read_lcas(path: Path, frame_names: list[str]) -> Labels:
    def parse(w, _):
        lo, hi = np.array(w[4:7], float), np.array(w[7:10], float)
        return LabelBox(center_m=(lo + hi) / 2, size_m=hi - lo, yaw_rad=0.0, cls=normalize_class(w[0]), raw_class=w[0])

    return _per_frame_txt(path, frame_names, parse, "lcas")


def _read_kitti(path: Path, frame_names: list[str]) -> Labels:
    label_dir = path if path.name == "label_2" else path / "label_2"
    calib_dir = label_dir.parent / "calib"
    if not calib_dir.is_dir():
        raise LabelError(f"{label_dir}: KITTI labels are in the camera frame and need calib/ beside label_2/")

    dont_care: dict[Path, list] = {}  # each file's DontCare boxes in the image (left, top, right, bottom)

    def parse(w, f):
        if w[0] == "DontCare":
            box = [float(v) for v in w[4:8]]
            if len(box) != 4:
                raise ValueError("a DontCare label without its image box")
            dont_care.setdefault(f, []).append(box)
            return None
        h, wd, l, x, y, z, ry = (float(v) for v in w[8:15])
        cam_to_velo = _kitti_calib(calib_dir / f.name)[1]
        bottom = np.array([x, y - h / 2, z, 1.0])  # camera y points down: lift to the box centre
        center = (cam_to_velo @ bottom)[:3]
        return LabelBox(
            center_m=center,
            size_m=np.array([l, wd, h]),
            yaw_rad=-ry - np.pi / 2,
            cls=normalize_class(w[0]),
            raw_class=w[0],
        )

    labels = _per_frame_txt(label_dir, frame_names, parse, "kitti")
    for i, f in _match(sorted(label_dir.glob("*.txt")), frame_names)[0]:
        velo_to_cam, _, p2 = _kitti_calib(calib_dir / f.name)
        boxes = np.array(dont_care.get(f, []), dtype=float).reshape(-1, 4)
        labels.frames[i].view = CameraView(p2 @ velo_to_cam, 2 * float(p2[0, 2]), boxes)
    return labels


@lru_cache(maxsize=64)
def _kitti_calib(calib: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(4×4 transform from the Velodyne frame to KITTI's rectified camera frame, its inverse, 3×4 projection P2 of
    the left colour camera's image, whose labels these are)."""
    if not calib.is_file():
        raise LabelError(f"{calib}: missing KITTI calibration for this label file")
    values = {}
    for line in calib.read_text().splitlines():
        if ":" in line:
            key, rest = line.split(":", 1)
            values[key.strip()] = np.array(rest.split(), float)
    try:
        r0 = np.eye(4)
        r0[:3, :3] = values["R0_rect"].reshape(3, 3)
        tr = np.eye(4)
        tr[:3, :4] = values["Tr_velo_to_cam"].reshape(3, 4)
        p2 = values["P2"].reshape(3, 4)
    except (KeyError, ValueError) as err:
        raise LabelError(f"{calib}: KITTI calibration lacks R0_rect, Tr_velo_to_cam or P2 ({err})") from None
    velo_to_cam = r0 @ tr
    return velo_to_cam, np.linalg.inv(velo_to_cam), p2
