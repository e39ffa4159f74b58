"""The detector network's forward pass in numpy (and a few numba loops), for inference on a CPU: the same
function as LoPFNet, several times faster than torch's own 3D convolutions on grids this small.

- The first convolution reads the occupancy grid, which is mostly empty: each filled voxel adds its share to
  the 27 outputs that read it.
- A convolution to one channel is one product of every voxel with every kernel tap, and a compiled sum of the
  27 taps of each voxel.
- The others are im2col (a fixed gather on the zero-padded grid, four clusters at a time so that it stays in the
  core's cache) and one matrix product. Taps that only ever read the border (on a side of one voxel) are left
  out; a skip connection's two inputs are padded side by side in one pass.
- A stride-2 transposed convolution is one product and a compiled sum of the at most 8 contributions each output
  voxel receives, with its bias and ReLU.

All index tables depend only on the grid and are built once.
"""

from __future__ import annotations

from functools import cache

import numpy as np
from numba import njit


@cache
def _conv_taps(shape: tuple[int, int, int]) -> np.ndarray:
    """(V, 27) index, into the padded grid flattened, of each voxel's 27 neighbours (order kx, ky, kz)."""
    X, Y, Z = shape
    py, pz = Y + 2, Z + 2
    x, y, z = np.meshgrid(np.arange(X), np.arange(Y), np.arange(Z), indexing="ij")
    taps = [((x + kx) * py + (y + ky)) * pz + (z + kz) for kx in range(3) for ky in range(3) for kz in range(3)]
    return np.stack([t.ravel() for t in taps], 1)


@cache
def _live_taps(shape: tuple[int, int, int]) -> np.ndarray:
    """The kernel taps that reach inside the grid from some voxel (on a side of 1, only the middle one does):
    the others multiply the zero border only, and are left out of the products."""
    return np.flatnonzero([all(s > 1 or k == 1 for s, k in zip(shape, ks, strict=True)) for ks in np.ndindex(3, 3, 3)])


@cache
def _neighbours(shape: tuple[int, int, int]) -> np.ndarray:
    """(V, 27) index of the voxel that tap (kx, ky, kz) of each voxel reads, in the grid flattened; -1 outside."""
    X, Y, Z = shape
    out = np.full((X * Y * Z, 27), -1, dtype=np.int64)
    for v, (x, y, z) in enumerate(np.ndindex(X, Y, Z)):
        for t, (kx, ky, kz) in enumerate(np.ndindex(3, 3, 3)):
            i, j, k = x + kx - 1, y + ky - 1, z + kz - 1
            if 0 <= i < X and 0 <= j < Y and 0 <= k < Z:
                out[v, t] = (i * Y + j) * Z + k
    return out


@cache
def _up_taps(shape_in: tuple[int, int, int]) -> np.ndarray:
    """For ConvTranspose3d(k=3, stride=2, padding=1, output_padding=1): (V_out, 8) index into the flattened
    (V_in × 27) products of the input voxels with the kernel taps that land on each output voxel; V_in × 27
    where fewer than 8 do."""
    X, Y, Z = shape_in
    zero = X * Y * Z * 27
    out = np.full((2 * X * 2 * Y * 2 * Z, 8), zero, dtype=np.int64)
    count = np.zeros(len(out), dtype=np.int64)
    for ix in range(X):
        for iy in range(Y):
            for iz in range(Z):
                i = (ix * Y + iy) * Z + iz
                for kx in range(3):
                    for ky in range(3):
                        for kz in range(3):
                            ox, oy, oz = 2 * ix - 1 + kx, 2 * iy - 1 + ky, 2 * iz - 1 + kz
                            if 0 <= ox < 2 * X and 0 <= oy < 2 * Y and 0 <= oz < 2 * Z:
                                o = (ox * 2 * Y + oy) * 2 * Z + oz
                                out[o, count[o]] = i * 27 + (kx * 3 + ky) * 3 + kz
                                count[o] += 1
    return out


def _pad(*parts: np.ndarray) -> np.ndarray:
    """(B, X, Y, Z, C_i)... -> (B, (X+2)(Y+2)(Z+2), sum C_i): the parts side by side along the channels (a
    skip connection's concatenation), with a zero border."""
    if len(parts) == 1:
        return _pad_into(parts[0], parts[0], 0)
    return _pad_into(parts[0], parts[1], 1)


@njit(cache=True)
def _pad_into(a, b, two):
    """a, and b beside it when `two`, in a zero-bordered grid (numpy's strided copies of a few channels are slow)."""
    B, X, Y, Z, ca = a.shape
    cb = b.shape[4] if two else 0
    out = np.zeros((B, X + 2, Y + 2, Z + 2, ca + cb), dtype=a.dtype)
    for n in range(B):
        for x in range(X):
            for y in range(Y):
                for z in range(Z):
                    for c in range(ca):
                        out[n, x + 1, y + 1, z + 1, c] = a[n, x, y, z, c]
                    for c in range(cb):
                        out[n, x + 1, y + 1, z + 1, ca + c] = b[n, x, y, z, c]
    return out.reshape(B, -1, ca + cb)


@njit(cache=True)
def _conv_one_in(x, nb, w, bias):
    """A convolution from one channel, x (B, V) -> (B, V, C) with bias and ReLU, summed from the voxels that are
    not zero (an occupancy grid is mostly empty). Tap t of voxel v reads voxel nb[v, t] (-1: outside), so
    voxel i is read by tap t of voxel nb[i, 26 - t]."""
    B, V = x.shape
    C = w.shape[1]
    out = np.empty((B, V, C), dtype=np.float32)
    for b in range(B):
        for v in range(V):
            for c in range(C):
                out[b, v, c] = bias[c]
        for i in range(V):
            xi = x[b, i]
            if xi != 0:
                for t in range(27):
                    v = nb[i, 26 - t]
                    if v >= 0:
                        for c in range(C):
                            out[b, v, c] += xi * w[t, c]
        for v in range(V):
            for c in range(C):
                out[b, v, c] = max(out[b, v, c], 0.0)
    return out


@njit(cache=True)
def _tap_sum(prod, nb, bias):
    """A convolution to one channel from the products of every voxel with every tap, prod (B, V, 27) -> (B, V):
    bias + the 27 products each voxel's taps (nb, -1: outside) read."""
    B, V, _ = prod.shape
    out = np.empty((B, V), dtype=np.float32)
    for b in range(B):
        for v in range(V):
            s = bias
            for t in range(27):
                i = nb[v, t]
                if i >= 0:
                    s += prod[b, i, t]
            out[b, v] = s
    return out


@njit(cache=True)
def _up_sum(prod, up, bias):
    """(B, V_in × 27, C) products of the input voxels with the kernel taps -> (B, V_out, C): bias + the at
    most 8 products landing on each output voxel (up; the index V_in × 27 means none), then ReLU."""
    B, n, C = prod.shape
    V = up.shape[0]
    out = np.empty((B, V, C), dtype=prod.dtype)
    for b in range(B):
        for v in range(V):
            for c in range(C):
                out[b, v, c] = bias[c]
            for j in range(up.shape[1]):
                e = up[v, j]
                if e < n:
                    for c in range(C):
                        out[b, v, c] += prod[b, e, c]
            for c in range(C):
                out[b, v, c] = max(out[b, v, c], 0.0)
    return out


class FastLoPFNet:
    """Inference-only twin of a LoPFNet (weights copied out of it)."""

    def __init__(self, net):
        sd = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in net.state_dict().items()}
        self.use_2d, self.use_3d = net.use_2d, net.use_3d
        self._live_cache: dict = {}
        self.w = {}
        for name in ("c1", "c2", "c3", "c4", "c5"):
            w = sd.get(f"branch_3d.{name}.weight")
            if w is not None:  # (Cout, Cin, 3, 3, 3)
                self.w[name] = (
                    np.ascontiguousarray(w.transpose(2, 3, 4, 1, 0).reshape(-1, w.shape[0])),  # im2col
                    np.ascontiguousarray(w.transpose(1, 2, 3, 4, 0).reshape(w.shape[1], -1)),  # taps
                    sd[f"branch_3d.{name}.bias"],
                    w.shape[1],
                    w.shape[0],
                )
        for name in ("u1", "u2"):
            w = sd.get(f"branch_3d.{name}.weight")
            if w is not None:  # (Cin, Cout, 3, 3, 3)
                self.w[name] = (
                    np.ascontiguousarray(w.transpose(0, 2, 3, 4, 1).reshape(w.shape[0], -1)),
                    sd[f"branch_3d.{name}.bias"],
                    w.shape[1],
                )
        self.dense = {
            k: (sd[f"{k}.weight"].T.copy(), sd[f"{k}.bias"]) for k in ("branch_2d.0", "head") if f"{k}.weight" in sd
        }
        if "branch_3d.dense.weight" in sd:  # (out, in), as torch keeps it: applied as W x^T
            self.dense_t = (np.ascontiguousarray(sd["branch_3d.dense.weight"]), sd["branch_3d.dense.bias"])

    CHUNK = 4  # clusters whose im2col matrix goes to one product: it stays in the core's cache

    def _conv(self, name: str, *parts: np.ndarray, relu: bool = True) -> np.ndarray:
        """The 3 × 3 × 3 convolution `name` of the parts side by side along the channels (a skip connection)."""
        w_col, w_taps, bias, cin, cout = self.w[name]
        b, X, Y, Z, _ = parts[0].shape
        shape = (X, Y, Z)
        if cin == 1 and relu:  # from the occupancy grid: summed from its filled voxels
            return _conv_one_in(parts[0].reshape(b, -1), _neighbours(shape), w_col, bias).reshape(b, X, Y, Z, cout)
        if cout == 1:  # the products of every voxel with every tap, and the 27 taps of each voxel summed
            x = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=4)
            prod = (x.reshape(-1, cin) @ w_taps).reshape(b, -1, 27)
            y = _tap_sum(prod, _neighbours(shape), np.float32(bias[0])).reshape(b, X, Y, Z, 1)
            return np.maximum(y, 0, out=y) if relu else y
        return self._conv_dense(name, parts, relu)

    def _conv_dense(self, name: str, parts: tuple[np.ndarray, ...], relu: bool = True) -> np.ndarray:
        """im2col on the zero-padded grid, the taps that only ever read the border left out, and one product."""
        _, _, bias, cin, cout = self.w[name]
        b, X, Y, Z, _ = parts[0].shape
        taps, w_live = self._live(name, (X, Y, Z))
        flat = _pad(*parts)
        v = X * Y * Z
        y = np.empty((b * v, cout), np.float32)
        for s in range(0, b, self.CHUNK):
            col = np.take(flat[s : s + self.CHUNK], taps, axis=1).reshape(-1, w_live.shape[0])
            np.matmul(col, w_live, out=y[s * v : (s + self.CHUNK) * v])
        y += bias
        return (np.maximum(y, 0, out=y) if relu else y).reshape(b, X, Y, Z, cout)

    def _live(self, name: str, shape: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
        """The im2col gather of the taps that reach inside the grid, and the weights of those taps."""
        key = (name, shape)
        if key not in self._live_cache:
            w_col, _, _, cin, cout = self.w[name]
            live = _live_taps(shape)
            taps = np.ascontiguousarray(_conv_taps(shape)[:, live])
            self._live_cache[key] = (taps, np.ascontiguousarray(w_col.reshape(27, cin, cout)[live].reshape(-1, cout)))
        return self._live_cache[key]

    def _up(self, x: np.ndarray, name: str) -> np.ndarray:
        """The transposed convolution, then ReLU."""
        w, bias, cout = self.w[name]
        b, X, Y, Z, cin = x.shape
        prod = (np.ascontiguousarray(x).reshape(-1, cin) @ w).reshape(b, -1, cout)
        return _up_sum(prod, _up_taps((X, Y, Z)), bias).reshape(b, 2 * X, 2 * Y, 2 * Z, cout)

    @staticmethod
    def _pool(x: np.ndarray) -> np.ndarray:
        """2 × 2 × 2 max pooling, one axis at a time (numpy's multi-axis reductions are slow here)."""
        b, X, Y, Z, c = x.shape
        x = x.reshape(b, X // 2, 2, Y, Z, c)
        x = np.maximum(x[:, :, 0], x[:, :, 1]).reshape(b, X // 2, Y // 2, 2, Z, c)
        x = np.maximum(x[:, :, :, 0], x[:, :, :, 1]).reshape(b, X // 2, Y // 2, Z // 2, 2, c)
        return np.maximum(x[..., 0, :], x[..., 1, :])

    def _dense(self, x: np.ndarray, name: str) -> np.ndarray:
        w, bias = self.dense[name]
        return x @ w + bias

    def logits(self, x2d: np.ndarray, x3d: np.ndarray) -> np.ndarray:
        """x2d (B, 145) float32, x3d (B, X, Y, Z) float32 -> (B, 2)."""
        parts = []
        if self.use_2d:
            parts.append(np.maximum(self._dense(x2d, "branch_2d.0"), 0))
        if self.use_3d:
            a = self._conv("c1", x3d[..., None])
            b = self._conv("c2", self._pool(a))
            c = self._conv("c3", self._pool(b))
            u = self._up(c, "u1")
            u = self._up(np.concatenate([u, b], axis=4), "u2")
            u = self._conv("c4", u, a)
            u = 0.5 + 0.5 * np.tanh(0.5 * self._conv("c5", u, relu=False))  # the sigmoid, without overflow
            # torch flattens (C=1, X, Y, Z) in the same order as (X, Y, Z, C=1); the product as W x^T, which
            # OpenBLAS runs two to three times faster than x W^T for a frame's clusters on 256 voxels
            w_t, bias = self.dense_t
            parts.append(np.maximum((w_t @ u.reshape(len(u), -1).T).T + bias, 0))
        return self._dense(np.concatenate(parts, axis=1), "head")
