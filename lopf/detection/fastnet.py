"""The detector network's forward pass in numpy (and one numba loop), for inference on a CPU: the same function
as LoPFNet, about three times faster than torch's own 3D convolutions on grids this small.

Each 3 × 3 × 3 convolution is one matrix product: im2col (a fixed gather on the zero-padded grid, four clusters
at a time so that it stays in the core's cache) when it has fewer input than output channels, else the products
of every voxel with every kernel tap first and a fixed gather-sum of the 27 taps after (np.take, whose result is
contiguous; fancy indexing's is not). A stride-2 transposed convolution is one product and a compiled sum of the
at most 8 contributions each output voxel receives, with its bias and ReLU. All index tables depend only on the
grid and are built once.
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


def _sum_last(a: np.ndarray) -> np.ndarray:
    """Sum over a short last axis, as a matrix-vector product (numpy's own sum is slow on many short rows)."""
    return (a.reshape(-1, a.shape[-1]) @ np.ones(a.shape[-1], a.dtype)).reshape(a.shape[:-1])


def _pad(x: np.ndarray) -> np.ndarray:
    """(B, X, Y, Z, C) -> (B, (X+2)(Y+2)(Z+2), C) with a zero border."""
    b, X, Y, Z, c = x.shape
    p = np.zeros((b, X + 2, Y + 2, Z + 2, c), dtype=x.dtype)
    p[:, 1:-1, 1:-1, 1:-1] = x
    return p.reshape(b, -1, c)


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
            k: (sd[f"{k}.weight"].T.copy(), sd[f"{k}.bias"])
            for k in ("branch_2d.0", "branch_3d.dense", "head")
            if f"{k}.weight" in sd
        }

    CHUNK = 4  # clusters whose im2col matrix goes to one product: it stays in the core's cache

    def _conv(self, x: np.ndarray, name: str, relu: bool = True) -> np.ndarray:
        w_col, w_taps, bias, cin, cout = self.w[name]
        b, X, Y, Z, _ = x.shape
        taps = _conv_taps((X, Y, Z))
        flat = _pad(x)
        if cout == 1:  # the products laid out (B, voxel × tap) as they come, and the 27 taps gathered and summed
            prod = (flat.reshape(-1, cin) @ w_taps).reshape(b, -1)
            y = _sum_last(np.take(prod, taps * 27 + np.arange(27), axis=1)).reshape(-1, 1)
        elif cin <= cout:
            v = X * Y * Z
            y = np.empty((b * v, cout), np.float32)
            for s in range(0, b, self.CHUNK):
                col = np.take(flat[s : s + self.CHUNK], taps, axis=1).reshape(-1, 27 * cin)
                np.matmul(col, w_col, out=y[s * v : (s + self.CHUNK) * v])
        else:  # every voxel × every tap, channels first, so that the 27-tap sum runs along the last axis
            prod = (flat.reshape(-1, cin) @ w_taps).reshape(b, -1, cout).transpose(0, 2, 1).copy()
            pick = taps * 27 + np.arange(27)  # tap t of output voxel v reads input voxel taps[v, t]
            y = _sum_last(np.take(prod, pick, axis=2)).transpose(0, 2, 1).reshape(-1, cout)
        y += bias
        return (np.maximum(y, 0, out=y) if relu else y).reshape(b, X, Y, Z, cout)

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
            a = self._conv(x3d[..., None], "c1")
            b = self._conv(self._pool(a), "c2")
            c = self._conv(self._pool(b), "c3")
            u = self._up(c, "u1")
            u = self._up(np.concatenate([u, b], axis=4), "u2")
            u = self._conv(np.concatenate([u, a], axis=4), "c4")
            u = 0.5 + 0.5 * np.tanh(0.5 * self._conv(u, "c5", relu=False))  # the sigmoid, without overflow
            # torch flattens (C=1, X, Y, Z) in the same order as (X, Y, Z, C=1)
            parts.append(np.maximum(self._dense(u.reshape(len(u), -1), "branch_3d.dense"), 0))
        return self._dense(np.concatenate(parts, axis=1), "head")
