"""The person classifier: the network, its feature settings and feature normalisation, from a checkpoint that
describes itself (nothing about it is repeated in code or config), run on all clusters of a frame at once."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from lopf.detection.features import Features, FeatureSpec
from lopf.errors import ConfigError

FORMAT = "lopf-detector"


def shipped_checkpoint() -> Path:
    return Path(str(resources.files("lopf") / "data" / "detector.pt"))


class Classifier:
    def __init__(self, net, spec: FeatureSpec, norm: dict, threshold: float = 0.5, meta: dict | None = None):
        from lopf.detection.fastnet import FastLoPFNet

        self.net, self.spec, self.norm, self.threshold = net.eval(), spec, norm, threshold
        self.meta = meta or {}
        self.fast = FastLoPFNet(self.net)

    @classmethod
    def load(cls, path: str | Path | None = None, threshold: float = 0.5, grid=None, threads: int = 1) -> Classifier:
        import torch

        from lopf.detection.model import LoPFNet

        torch.set_num_threads(threads)
        # numpy's BLAS runs the network (lopf.detection.fastnet): its products are small, and threads beyond the
        # configured ones only spin against the rest of the loop
        threadpool_limits(threads, user_api="blas")
        path = Path(path) if path else shipped_checkpoint()
        if not path.is_file():
            raise ConfigError(f"{path}: no such checkpoint (classifier.checkpoint)")
        try:
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as err:  # torch raises several types for files that are not checkpoints
            raise ConfigError(f"{path}: not a readable checkpoint ({type(err).__name__}: {err})") from None
        if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
            raise ConfigError(f"{path}: not a lopf detector checkpoint")
        try:
            hp = ckpt["hparams"]
            spec = FeatureSpec(
                grid=tuple(hp["grid"]),
                f3_bins=tuple(hp["f3_bins"]),
                f4_bins=tuple(hp["f4_bins"]),
                voxel_pad_m=float(hp["voxel_pad_m"]),
            )
            if grid is not None and tuple(grid) != spec.grid:
                raise ConfigError(
                    f"{path}: the checkpoint's voxel grid is {_x(spec.grid)}, the config asks for "
                    f"{_x(grid)} (classifier.grid)"
                )
            net = LoPFNet(
                grid=spec.grid,
                n_2d=spec.n_2d,
                width=int(hp["width"]),
                use_2d=bool(hp["use_2d"]),
                use_3d=bool(hp["use_3d"]),
            )
            net.load_state_dict(ckpt["state_dict"])
            norm = {k: float(v) for k, v in ckpt["norm"].items()}
        except ConfigError:
            raise
        except (KeyError, TypeError, ValueError, RuntimeError) as err:
            raise ConfigError(f"{path}: corrupt checkpoint ({type(err).__name__}: {err})") from None
        return cls(net, spec, norm, threshold, ckpt.get("meta", {}))

    @classmethod
    def from_config(cls, cfg) -> Classifier:
        return cls.load(cfg.checkpoint or None, cfg.threshold, cfg.grid, cfg.threads)

    def save(self, path: Path, meta: dict | None = None) -> None:
        import torch

        hp = {
            "grid": list(self.spec.grid),
            "f3_bins": list(self.spec.f3_bins),
            "f4_bins": list(self.spec.f4_bins),
            "voxel_pad_m": self.spec.voxel_pad_m,
            "width": self.net.head.in_features // (int(self.net.use_2d) + int(self.net.use_3d)),
            "use_2d": self.net.use_2d,
            "use_3d": self.net.use_3d,
        }
        torch.save(
            {
                "format": FORMAT,
                "version": 1,
                "hparams": hp,
                "norm": self.norm,
                "state_dict": self.net.state_dict(),
                "meta": meta or self.meta,
            },
            path,
        )

    def inputs(self, f: Features) -> tuple[np.ndarray, np.ndarray]:
        """(x2d (K, 145), x3d (K, X, Y, Z)) float32, f1 and f2 standardised."""
        return standardized_inputs(f, self.norm)

    def person_probability(self, f: Features) -> np.ndarray:
        """(K,) probability that each cluster is a person, all clusters in one forward pass."""
        if len(f) == 0:
            return np.zeros(0, dtype=np.float32)
        logits = self.fast.logits(*self.inputs(f))
        z = logits - logits.max(axis=1, keepdims=True)
        e = np.exp(z)
        return (e[:, 0] / e.sum(axis=1)).astype(np.float32)


def standardized_inputs(f: Features, norm: dict) -> tuple[np.ndarray, np.ndarray]:
    x2d = f.flat_2d().astype(np.float32)
    x2d[:, 0] = (x2d[:, 0] - norm["f1_mean"]) / norm["f1_std"]
    x2d[:, 1] = (x2d[:, 1] - norm["f2_mean"]) / norm["f2_std"]
    return x2d, f.f5.astype(np.float32)


def _x(grid) -> str:
    return " × ".join(str(g) for g in grid)
