"""Cluster datasets: the clusters that lopf's own detector front end (ground, outliers, clusters) cuts from
labelled recordings, each labelled person / not person, with its features f1-f5.

Simulated recordings label a cluster by its points' instances (a person when most of its points belong to one
person); real ones, which have boxes only, by its points in the person boxes (a person when most lie in one).
Denser sensors are thinned to the 16 beams of a VLP-16 for most of their frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lopf.detection.detector import Detector
from lopf.detection.features import FeatureSpec, compute_features
from lopf.points import make_points

VLP16_BEAMS = np.arange(-15.0, 16.0, 2.0)


@dataclass
class ClusterSet:
    """Clusters as point clouds (concatenated; cluster i is points[offsets[i]:offsets[i + 1]]) with labels."""

    points: np.ndarray  # (P, 3) float32, sensor frame
    intensity: np.ndarray  # (P,) float32 (0 where the recording has none)
    offsets: np.ndarray  # (n + 1,)
    y: np.ndarray  # (n,) 1 person, 0 not
    range_m: np.ndarray  # (n,) horizontal distance of the cluster's centroid
    height_m: np.ndarray  # (n,) height of the cluster's points
    group: np.ndarray  # (n,) recording the cluster comes from (splits keep recordings apart)
    kind: np.ndarray  # (n,) class of most of its points ("person", "wall", ...; "" when unknown)
    augmented: np.ndarray  # (n,) bool
    meta: dict = field(default_factory=dict)
    ring: np.ndarray | None = None  # (P,) int16 beam of each point, -1 where the recording has none

    def __post_init__(self):
        if self.ring is None:
            self.ring = np.full(len(self.points), -1, np.int16)

    def __len__(self) -> int:
        return len(self.y)

    def labels(self) -> np.ndarray:
        return np.repeat(np.arange(len(self)), np.diff(self.offsets))

    def features(self, spec: FeatureSpec) -> tuple[np.ndarray, np.ndarray]:
        """(x2d (n, 145) with f1, f2 raw, f5 (n, X, Y, Z)) float32."""
        return cloud_features(self.points, np.diff(self.offsets), spec)

    def subset(self, mask: np.ndarray) -> ClusterSet:
        idx = np.flatnonzero(mask)
        counts = np.diff(self.offsets)[idx]
        take = (
            np.concatenate([np.arange(self.offsets[i], self.offsets[i + 1]) for i in idx])
            if len(idx)
            else np.zeros(0, dtype=np.int64)
        )
        return ClusterSet(
            self.points[take],
            self.intensity[take],
            np.concatenate([[0], np.cumsum(counts)]),
            *(getattr(self, f)[idx] for f in PER_CLUSTER),
            meta=self.meta,
            ring=self.ring[take],
        )

    @staticmethod
    def concat(sets: list[ClusterSet]) -> ClusterSet:
        sets = [s for s in sets if len(s)]
        if not sets:
            return empty()
        offsets = [np.zeros(1, dtype=np.int64)]
        base = 0
        for s in sets:
            offsets.append(s.offsets[1:] + base)
            base += s.offsets[-1]
        return ClusterSet(
            np.concatenate([s.points for s in sets]),
            np.concatenate([s.intensity for s in sets]),
            np.concatenate(offsets),
            *(np.concatenate([getattr(s, f) for s in sets]) for f in PER_CLUSTER),
            meta=sets[0].meta,
            ring=np.concatenate([s.ring for s in sets]),
        )

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path,
            points=self.points,
            intensity=self.intensity,
            offsets=self.offsets,
            ring=self.ring,
            **{f: getattr(self, f) for f in PER_CLUSTER},
            meta=np.array(repr(self.meta)),
        )

    @staticmethod
    def load(path: Path) -> ClusterSet:
        import ast

        with np.load(path, allow_pickle=False) as z:
            return ClusterSet(
                z["points"],
                z["intensity"],
                z["offsets"],
                *(z[f] for f in PER_CLUSTER),
                meta=ast.literal_eval(str(z["meta"])),
                ring=z["ring"] if "ring" in z.files else None,
            )


def cloud_features(points: np.ndarray, counts: np.ndarray, spec: FeatureSpec) -> tuple[np.ndarray, np.ndarray]:
    """(x2d with f1, f2 raw, f5) float32 of clusters concatenated in `points`, `counts` points each."""
    labels = np.repeat(np.arange(len(counts)), counts)
    f = compute_features(np.asarray(points, np.float64), labels, len(counts), spec)
    return f.flat_2d().astype(np.float32), f.f5.astype(np.float32)


PER_CLUSTER = ("y", "range_m", "height_m", "group", "kind", "augmented")


def empty() -> ClusterSet:
    return ClusterSet(
        np.zeros((0, 3), np.float32),
        np.zeros(0, np.float32),
        np.zeros(1, np.int64),
        np.zeros(0, np.int64),
        np.zeros(0, np.float32),
        np.zeros(0, np.float32),
        np.zeros(0, np.int64),
        np.zeros(0, str),
        np.zeros(0, bool),
    )


def decimate_to_vlp16(points: np.ndarray) -> np.ndarray:
    """Keep the rings of a denser sensor nearest to a VLP-16's beams (-15°..+15° every 2°), renumbered 0..15.
    Without a ring field, points within 0.2° of a beam's elevation are kept."""
    xyz = np.stack([points["x"], points["y"], points["z"]], 1)
    elev = np.degrees(np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1])))
    if "ring" in points.dtype.names:
        rings = points["ring"].astype(np.int64)
        n_rings = int(rings.max()) + 1 if len(rings) else 0
        med = np.array([np.median(elev[rings == r]) if np.any(rings == r) else np.nan for r in range(n_rings)])
        new = np.full(n_rings, -1)
        for b, beam in enumerate(VLP16_BEAMS):
            if np.all(np.isnan(med)):
                break
            r = int(np.nanargmin(np.abs(med - beam)))
            if abs(med[r] - beam) < 0.6:
                new[r] = b
        keep = new[rings] >= 0
        ring = new[rings[keep]]
    else:
        b = np.clip(np.round((elev + 15.0) / 2.0), 0, 15).astype(np.int64)
        keep = np.abs(elev - VLP16_BEAMS[b]) < 0.2
        ring = b[keep]
    out = points[keep].copy()
    if "ring" in out.dtype.names:
        out["ring"] = ring
        return out
    extra = {n: out[n] for n in out.dtype.names if n not in ("x", "y", "z")}
    return make_points(np.stack([out["x"], out["y"], out["z"]], 1), ring=ring.astype(np.uint16), **extra)


def cluster_labels_by_instance(
    points: np.ndarray, labels: np.ndarray, k: int, min_share: float = 0.5, piece_ratio: float = 0.0
):
    """(is person (k,), majority class name (k,)) from per-point `instance` and `class` fields. With
    `piece_ratio`, a cluster holding fewer of a person's points than this share of the person's largest
    cluster (an arm split off the body) is "person piece", not a person."""
    from lopf.sim.props import CLASSES

    member = labels >= 0
    lab, inst, cls = labels[member], points["instance"][member].astype(np.int64), points["class"][member]
    y = np.zeros(k, dtype=np.int64)
    kind = np.empty(k, dtype=object)
    order = np.lexsort((inst, lab))
    lab, inst, cls = lab[order], inst[order], cls[order]
    starts = np.searchsorted(lab, np.arange(k + 1))
    owner, held = np.full(k, -1, np.int64), np.zeros(k, np.int64)  # each cluster's main instance, its points there
    for c in range(k):
        i, cl = inst[starts[c] : starts[c + 1]], cls[starts[c] : starts[c + 1]]
        ids, counts = np.unique(i, return_counts=True)
        top = int(np.argmax(counts))
        major_cls = int(cl[np.searchsorted(i, ids[top])])
        kind[c] = CLASSES[major_cls] if major_cls < len(CLASSES) else str(major_cls)
        y[c] = int(kind[c] == "person" and counts[top] >= min_share * len(i))
        owner[c], held[c] = ids[top], counts[top]
    _pieces(y, kind, owner, held, piece_ratio)
    return y, kind.astype(str)


def _pieces(y: np.ndarray, kind: np.ndarray, owner: np.ndarray, held: np.ndarray, ratio: float) -> None:
    """Person clusters holding fewer of their owner's points than `ratio` times its largest cluster does are
    pieces, not people (in place)."""
    if ratio <= 0:
        return
    for o in np.unique(owner[y == 1]):
        same = np.flatnonzero((y == 1) & (owner == o))
        piece = same[held[same] < ratio * held[same].max()]
        y[piece] = 0
        kind[piece] = "person piece"


def cluster_labels_by_boxes(
    xyz: np.ndarray, labels: np.ndarray, k: int, boxes, min_share: float = 0.5, piece_ratio: float = 0.0
):
    """(is person (k,), class name (k,)) from label boxes: a person when most of its points lie in one person
    box (and, with `piece_ratio`, it is not a piece: see cluster_labels_by_instance)."""
    member = labels >= 0
    y = np.zeros(k, dtype=np.int64)
    kind = np.full(k, "", dtype=object)
    counts = np.bincount(labels[member], minlength=k)
    owner, held = np.full(k, -1, np.int64), np.zeros(k, np.int64)
    for b, box in enumerate(boxes):
        inside = box.contains(xyz) & member
        if not inside.any():
            continue
        hits = np.bincount(labels[inside], minlength=k)
        share = hits / np.maximum(counts, 1)
        major = share >= min_share
        kind[major] = box.cls
        if box.is_person:
            y[major] = 1
            owner[major], held[major] = b, hits[major]
    _pieces(y, kind, owner, held, piece_ratio)
    return y, kind.astype(str)


class Augmenter:
    """Copies of a cluster as the sensor might have seen it otherwise: turned about the sensor's z axis, moved
    farther along the line of sight, points dropped, jittered.

    Moved `f` times farther, a VLP-16 sees the cluster as it is seen: with the beams whose elevation ``e``
    satisfy tan e = tan(e_j) / f for its own beams e_j, and with points f times sparser along each beam. So of the
    cluster's own rings, each of the sensor's beams keeps the one nearest to it (when one lies within half the
    rings' spacing) and every ring keeps one point in f; a cluster without rings is thinned at random.
    """

    def __init__(self, rng: np.random.Generator, dropout=(0.0, 0.3), farther=(1.0, 2.2), noise_m=0.01):
        self.rng, self.dropout, self.farther, self.noise = rng, dropout, farther, noise_m

    def __call__(
        self, xyz: np.ndarray, intensity: np.ndarray, ring: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rng = self.rng
        ring = np.full(len(xyz), -1, np.int16) if ring is None else ring
        a = rng.uniform(-np.pi, np.pi)
        c, s = np.cos(a), np.sin(a)
        p = xyz @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        keep = np.ones(len(p), dtype=bool)
        f = rng.uniform(*self.farther)
        if f > 1.0:
            thin = farther_view(p, ring, f, rng)
            if thin.sum() >= 5:
                keep = thin
                p[:, :2] += p[:, :2].mean(axis=0) * (f - 1.0)  # the horizontal spacing grows with range
        drop = keep & (rng.random(len(p)) >= rng.uniform(*self.dropout))
        keep = drop if drop.sum() >= 5 else keep
        p = p[keep]
        return p + rng.normal(0.0, self.noise, p.shape), intensity[keep], ring[keep]


def farther_view(xyz: np.ndarray, ring: np.ndarray, f: float, rng: np.random.Generator) -> np.ndarray:
    """Which points of a cluster a VLP-16 would still see with the cluster `f` times farther (see Augmenter)."""
    along = rng.random(len(xyz)) < 1.0 / f
    if len(xyz) == 0 or np.any(ring < 0):
        return along
    slope = xyz[:, 2] / np.maximum(np.hypot(xyz[:, 0], xyz[:, 1]), 1e-6)  # tan of each point's elevation
    rings, inverse = np.unique(ring, return_inverse=True)
    own = np.array([np.median(slope[inverse == k]) for k in range(len(rings))])  # sorted by ring: by elevation
    spacing = np.median(np.diff(own)) if len(own) > 1 else np.tan(np.radians(2.0))
    wanted = np.tan(np.radians(VLP16_BEAMS)) * f  # own slopes that the beams reach from f times farther
    nearest = np.abs(own[None, :] - wanted[:, None]).argmin(axis=1)
    close = np.abs(own[nearest] - wanted) < max(spacing, 1e-4) / 2
    kept_rings = np.zeros(len(rings), dtype=bool)
    kept_rings[nearest[close]] = True
    return along & kept_rings[inverse]


def frame_clusters(
    detector: Detector,
    points: np.ndarray,
    truth,
    group: int,
    augmenter: Augmenter | None = None,
    copies: int = 0,
    piece_ratio: float = 0.0,
    in_view=None,
) -> ClusterSet:
    """The labelled clusters of one frame (and `copies` augmented copies of each); `piece_ratio`: see
    cluster_labels_by_instance. `in_view` (points (N, 3) -> (N,) bool; LabelFrame.in_view): where the labels hold;
    a cluster whose centre lies elsewhere is no negative, and is left out, unless it is a person."""
    seg = detector.segment(points)
    k = len(seg.boxes.yaw)
    if k == 0:
        return empty()
    if truth == "instances":
        y, kind = cluster_labels_by_instance(points[seg.index], seg.labels, k, piece_ratio=piece_ratio)
    else:
        y, kind = cluster_labels_by_boxes(seg.xyz, seg.labels, k, truth, piece_ratio=piece_ratio)
    order = np.argsort(seg.labels, kind="stable")
    order = order[seg.labels[order] >= 0]
    starts = np.searchsorted(seg.labels[order], np.arange(k + 1))
    inten = points["intensity"][seg.index] if "intensity" in points.dtype.names else np.zeros(len(seg.index))
    has_ring = "ring" in points.dtype.names
    beam = points["ring"][seg.index].astype(np.int16) if has_ring else np.full(len(seg.index), -1, np.int16)
    keep = np.ones(k, bool) if in_view is None else (in_view(seg.boxes.centroid) | (np.asarray(y) > 0))
    if not keep.any():
        return empty()
    clouds, values, rings, ys, kinds, aug = [], [], [], [], [], []
    for c in np.flatnonzero(keep):
        members = order[starts[c] : starts[c + 1]]
        pts, val, rg = seg.xyz[members], inten[members].astype(np.float32), beam[members]
        clouds.append(pts)
        values.append(val)
        rings.append(rg)
        ys.append(y[c])
        kinds.append(kind[c])
        aug.append(False)
        for _ in range(copies if augmenter is not None else 0):
            q, v, g = augmenter(pts, val, rg)
            clouds.append(q)
            values.append(v)
            rings.append(g)
            ys.append(y[c])
            kinds.append(kind[c])
            aug.append(True)
    counts = np.array([len(c) for c in clouds])
    centre = np.stack([c[:, :2].mean(axis=0) for c in clouds])
    return ClusterSet(
        points=np.concatenate(clouds).astype(np.float32),
        intensity=np.concatenate(values).astype(np.float32),
        offsets=np.concatenate([[0], np.cumsum(counts)]),
        y=np.asarray(ys, np.int64),
        range_m=np.hypot(centre[:, 0], centre[:, 1]).astype(np.float32),
        height_m=np.array([np.ptp(c[:, 2]) for c in clouds], np.float32),
        group=np.full(len(clouds), group, np.int64),
        kind=np.asarray(kinds, str),
        augmented=np.asarray(aug, bool),
        ring=np.concatenate(rings).astype(np.int16),
    )
