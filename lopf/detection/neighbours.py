"""Neighbourhoods of a frame's points, for outlier removal and Euclidean clustering.

A spinning LiDAR's scan is organised: ring × azimuth. `ScanNeighbourhood` places the points in that range
image and gives each point, as neighbour candidates, the next filled cell of its own ring on either side
(however many empty cells lie between: gaps are bridged as a Euclidean search would) and, on the two rings
above and below, the filled cells nearest its azimuth on either side. Each is one pass over the image (compiled):
O(N), no spatial index. Clouds without rings fall back to `TreeNeighbourhood` (a k-d tree). Both
give the mean distance to the m nearest neighbours, and the connected components of the neighbour pairs
closer than a tolerance.
"""

from __future__ import annotations

import numpy as np

from lopf.detection import kernels


class _Ranges:
    """The squared range of each point, computed once for outlier removal and the clusters' tolerance."""

    xyz: np.ndarray
    _range2: np.ndarray | None = None

    @property
    def range2(self) -> np.ndarray:
        if self._range2 is None:
            self._range2 = np.einsum("ij,ij->i", self.xyz, self.xyz)
        return self._range2


class ScanNeighbourhood(_Ranges):
    """The points in a ring × column image. A cell holds its nearest point; others falling in the same cell (a
    second return) join the nearest point around when close enough. The loops over the image are compiled
    (lopf.detection.kernels)."""

    def __init__(self, xyz: np.ndarray, ring: np.ndarray, columns: int | None = None):
        n = self.n = len(xyz)
        self.xyz = np.ascontiguousarray(xyz, dtype=np.float64)
        ring = np.ascontiguousarray(ring, dtype=np.int64)
        if columns is None:
            az = np.arctan2(xyz[:, 1], xyz[:, 0]).astype(np.float32)
            az[az < 0] += np.float32(2 * np.pi)
            columns = estimate_columns(az, ring)
        self.cols = columns
        self.rows, self.cell_of_point, self.occupant, self.shared = kernels.scan_cells(self.xyz, ring, columns)
        self.alive = np.ones(n, dtype=bool)
        self._cand: tuple[np.ndarray, np.ndarray] | None = None
        self._p32: np.ndarray | None = None
        self._stale = False  # points dropped since the candidates were found

    def _valid(self) -> np.ndarray:
        """(R*C,) the cells whose point is kept."""
        return kernels.kept_cells(self.occupant, self.alive)

    def _candidates(self) -> tuple[np.ndarray, np.ndarray]:
        """(R*C, K) candidate cells of each cell (-1: none) and the distances to them (inf: none): the next two
        filled cells along the ring, then the filled cells before / after the same azimuth on the two rings
        above (each pair of rings is seen once, from the lower)."""
        if self._cand is None or self._stale:
            valid = self._valid().reshape(self.rows, self.cols)
            if self._p32 is None:  # the distances are float32
                self._p32 = self.xyz.astype(np.float32)
            if self._cand is None:
                self._cand = kernels.candidates(valid, self._p32, self.occupant)
            else:  # points were dropped since: only the cells next to them change
                kernels.update_candidates(valid, self._p32, self.occupant, *self._cand)
            self._stale = False
        return self._cand

    def _shared_alive(self) -> tuple[np.ndarray, np.ndarray]:
        """Kept points that are not their cell's own, and their cells."""
        shared = np.flatnonzero(self.shared & self.alive)
        return shared, self.cell_of_point[shared]

    def mean_nn_distance(self, m: int) -> np.ndarray:
        """(N,) mean distance of each point to its m nearest among its candidates, both ways round."""
        cand, dist = self._candidates()
        v = kernels.mean_nn(cand, dist, m)[self.cell_of_point]
        shared, home = self._shared_alive()
        if len(shared):  # distances from such a point to its cell's point and the cell's candidates
            v[shared] = kernels.shared_mean_nn(self.xyz, shared, home, self.occupant, cand, m)
        return v

    def keep(self, mask: np.ndarray) -> None:
        """Drop the points not in mask."""
        self.alive &= mask
        self._stale = True

    def components(self, tol: np.ndarray) -> np.ndarray:
        """(N,) label of each point's connected component, points joined when neighbours closer than the first
        one's tolerance (-1 for dropped points). A point sharing a cell (a second return) takes the label of the
        nearest point among its cell and the cell's candidates when close enough, else one of its own."""
        cand, dist = self._candidates()
        tol = np.ascontiguousarray(np.broadcast_to(tol, (self.n,)), dtype=np.float64)
        return kernels.point_components(
            self.xyz, self.cell_of_point, self.occupant, self.alive, self.shared, cand, dist, tol
        )


class TreeNeighbourhood(_Ranges):
    """For clouds without rings: the k nearest neighbours (a k-d tree) for outlier removal, and for clusters the
    Euclidean criterion itself, on a grid of small voxels (points sharing one are closer than any tolerance
    and join): voxels join when their centroids are closer than the tolerance, searched in bands of equal
    tolerance. A k-nearest graph would not do: where a dense scan's rings lie farther apart than its points
    along a ring, every nearest neighbour is on the point's own ring and a body falls apart into its rings."""

    VOXEL_M = 0.1
    BAND_M = 0.05  # tolerance bands

    def __init__(self, xyz: np.ndarray, k: int = 12):
        from scipy.spatial import cKDTree

        self.n, self.xyz = len(xyz), xyz
        if self.n < 2:
            self.nbr = np.full((self.n, k), -1, dtype=np.int64)
            self.dist = np.full((self.n, k), np.inf)
        else:
            dist, idx = cKDTree(xyz).query(xyz, k=min(k + 1, self.n))
            self.nbr = np.atleast_2d(idx)[:, 1:].astype(np.int64)
            self.dist = np.atleast_2d(dist)[:, 1:]
        self.alive = np.ones(self.n, dtype=bool)

    def mean_nn_distance(self, m: int) -> np.ndarray:
        m = min(m, self.dist.shape[1])
        return self.dist[:, :m].mean(axis=1) if m else np.full(self.n, np.inf)

    def keep(self, mask: np.ndarray) -> None:
        self.alive &= mask

    def components(self, tol: np.ndarray) -> np.ndarray:
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components
        from scipy.spatial import cKDTree

        labels = np.full(self.n, -1, dtype=np.int64)
        idx = np.flatnonzero(self.alive)
        if len(idx) == 0:
            return labels
        p = self.xyz[idx]
        key = np.floor(p / self.VOXEL_M).astype(np.int64)
        key -= key.min(axis=0)
        span = key.max(axis=0) + 1
        voxel_of = np.unique((key[:, 0] * span[1] + key[:, 1]) * span[2] + key[:, 2], return_inverse=True)[1]
        v = int(voxel_of.max()) + 1
        cnt = np.bincount(voxel_of, minlength=v)
        centre = np.stack([np.bincount(voxel_of, p[:, a], v) for a in range(3)], 1) / cnt[:, None]
        vtol = np.zeros(v)
        np.maximum.at(vtol, voxel_of, tol[idx])
        tree = cKDTree(centre)
        band = np.ceil(vtol / self.BAND_M - 1e-9).astype(np.int64)
        a, b = [], []
        for k in np.unique(band):
            members = np.flatnonzero(band == k)
            pairs = cKDTree(centre[members]).sparse_distance_matrix(tree, k * self.BAND_M, output_type="ndarray")
            close = pairs["v"] < vtol[members][pairs["i"]]
            a.append(members[pairs["i"][close]])
            b.append(pairs["j"][close])
        a, b = np.concatenate(a), np.concatenate(b)
        graph = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(v, v))
        labels[idx] = connected_components(graph, directed=False)[1][voxel_of]
        return labels


def estimate_columns(az: np.ndarray, ring: np.ndarray) -> int:
    """Azimuth columns per turn: 2π over the typical step between successive points of the fullest ring."""
    if len(az) < 10:
        return 1800
    fullest = az[ring == int(np.argmax(np.bincount(ring)))]
    steps = np.diff(np.sort(fullest))
    steps = steps[steps > 1e-5]
    if len(steps) == 0:
        return 1800
    return int(np.clip(round(2 * np.pi / float(np.median(steps))), 64, 8192))


def neighbourhood(xyz: np.ndarray, ring: np.ndarray | None, mode: str = "auto", columns: int | None = None):
    if mode == "kdtree" or (mode == "auto" and ring is None):
        return TreeNeighbourhood(xyz)
    if ring is None:
        raise ValueError("scan-order neighbours need a ring field")
    return ScanNeighbourhood(xyz, ring, columns)
