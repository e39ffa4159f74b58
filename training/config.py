"""Training configuration (configs/train/*.yaml): strict, every key with a default."""

from __future__ import annotations

from pathlib import Path

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from lopf.config import load_config
from lopf.errors import ConfigError


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class DatasetConfig(Strict):
    out: str = Field("training/data/clusters.npz", description="where the cluster dataset is written")
    scenarios: list[str] = Field(default_factory=lambda: ["all"], description="suite scenarios, or all")
    seeds: list[int] = Field(default_factory=lambda: list(range(6)))
    frames: int = Field(40, ge=1, description="frames taken per scenario and seed")
    every: int = Field(10, ge=1, description="... one in every this many")
    sensors: dict[str, float] = Field(
        default_factory=lambda: {"vlp16": 0.6, "vlp32c": 0.1, "hdl32e": 0.1, "hdl64e": 0.1, "os1-64": 0.1}
    )
    decimate: float = Field(0.7, ge=0, le=1, description="share of denser sensors' frames thinned to 16 beams")
    mount_height_m: tuple[float, float] = (0.6, 1.2)
    copies: int = Field(1, ge=0, description="augmented copies of each cluster")
    piece_ratio: float = Field(
        0.0,
        ge=0,
        le=1,
        description="a cluster with fewer of a person's points than this share of the person's largest cluster "
        "(an arm split off the body) is not a person; 0: every cluster of a person's points is (the shipped recipe)",
    )
    workers: int = Field(2, ge=1)
    lopf: dict = Field(
        default_factory=dict,
        description="lopf settings for the detector front end that cuts the clusters, as in configs/default.yaml "
        "(e.g. {clustering: {tolerance_m: 0.2}}); the rest keep lopf's defaults. Train on the clusters you will run",
    )
    recordings: list[dict] = Field(
        default_factory=list, description="your own labelled recordings: [{source: PATH, labels: PATH}]"
    )


class TrainConfig(Strict):
    grid: tuple[int, int, int] = (8, 8, 4)
    use_2d: bool = True
    use_3d: bool = True
    epochs: int = Field(1000, ge=1, description="at most (the paper's setting); early stopping ends sooner")
    patience: int = Field(25, ge=1, description="epochs without a better validation loss before stopping")
    batch: int = Field(256, ge=1)
    augment: float = Field(
        0.5, ge=0, le=1, description="share of the training clusters replaced every epoch by a fresh augmented copy"
    )
    lr: float = 1e-3
    betas: tuple[float, float] = (0.9, 0.99)
    eps: float = 1e-8
    test_fraction: float = Field(0.1, gt=0, lt=1, description="recordings held out for the final test")
    val_fraction: float = Field(0.1, gt=0, lt=1, description="training recordings used for early stopping")
    seed: int = 0
    threads: int = 2
    out: str = Field("lopf/data/detector.pt", description="checkpoint written")
    report: str = Field("training/results/train.md", description="evaluation report written")


class TrainingConfig(Strict):
    dataset: DatasetConfig = Field(default_factory=DatasetConfig)
    train: TrainConfig = Field(default_factory=TrainConfig)


def load(path: str | Path | None) -> TrainingConfig:
    if path is None:
        return TrainingConfig()
    try:
        cfg = TrainingConfig.model_validate(yaml.safe_load(Path(path).read_text()) or {})
    except OSError as err:
        raise ConfigError(f"{path}: cannot read: {err.strerror or err}") from None
    except (yaml.YAMLError, ValidationError) as err:
        raise ConfigError(f"{path}: {err}") from None
    try:
        load_config(overrides=cfg.dataset.lopf)
    except ConfigError as err:
        raise ConfigError(f"{path}: dataset.lopf: {str(err).split(': ', 1)[-1]}") from None
    return cfg
