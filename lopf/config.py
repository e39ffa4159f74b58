"""Typed, strict configuration: one model per component, unknown keys rejected, YAML files of overrides.

`load_config(path)` starts from the defaults and applies only what the file states; an unknown or invalid
key raises ConfigError naming the key and the file. `dump_config(cfg)` writes every key with its
description; `configs/default.yaml` is exactly `dump_config(LopfConfig())`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from lopf.errors import ConfigError
from lopf.sensors import PACKET_SENSORS


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class SourceConfig(Strict):
    sensor: str = Field(
        "vlp16", description=f"model of raw Velodyne packets (pcap, VelodyneScan, UDP): {' | '.join(PACKET_SENSORS)}"
    )
    return_mode: Literal["both", "strongest", "last"] = Field(
        "both", description="returns kept from dual-return streams: both (identical pairs once) | strongest | last"
    )
    rate_hz: float = Field(10.0, gt=0, description="frame rate of folders whose file names carry no time stamp")
    data_port: int = Field(2368, ge=1, le=65535, description="UDP port of Velodyne data packets")
    position_port: int = Field(8308, ge=1, le=65535, description="UDP port of Velodyne position packets")

    @field_validator("sensor")
    @classmethod
    def _known_sensor(cls, v: str) -> str:
        if v.lower() not in PACKET_SENSORS:
            raise ValueError(f"unknown sensor {v!r}; known: {', '.join(PACKET_SENSORS)}")
        return v.lower()


class RoiConfig(Strict):
    min_range_m: float = Field(0.4, ge=0, description="closer points are dropped (the robot itself)")
    max_range_m: float = Field(25.0, gt=0, description="farther points are dropped")
    max_height_m: float = Field(2.4, gt=0, description="points higher above the ground plane are dropped")


class GroundConfig(Strict):
    distance_m: float = Field(0.12, gt=0, description="RANSAC inlier distance to the plane")
    distance_per_m: float = Field(0.008, ge=0, description="the inlier distance grows by this per metre of range")
    iterations: int = Field(50, ge=1, description="RANSAC hypotheses per frame")
    sample: int = Field(2000, ge=50, description="candidate points each hypothesis is scored on")
    candidate_range_m: float = Field(15.0, gt=0, description="the plane is fitted on points within this range")
    below_sensor_m: float = Field(0.3, ge=0, description="... and at least this far below the sensor")
    prior_band_m: float = Field(0.3, gt=0, description="with last frame's plane, candidates lie within this of it")
    max_tilt_deg: float = Field(25.0, gt=0, le=80, description="a plane tilted more from the sensor's z is rejected")


class OutlierConfig(Strict):
    enabled: bool = Field(True, description="statistical outlier removal on the non-ground points")
    neighbours: int = Field(3, ge=1, description="m: mean distance to the m nearest neighbours")
    std_ratio: float = Field(1.0, gt=0, description="outlier when that mean exceeds mu + std_ratio sigma")
    relative: bool = Field(True, description="divide that mean by the scan's spacing at the point's range")


class ClusterConfig(Strict):
    tolerance_m: float = Field(0.25, gt=0, description="Euclidean clustering: points closer than this connect")
    tolerance_per_m: float = Field(0.04, ge=0, description="... or closer than this times their range")
    neighbours: Literal["auto", "scan", "kdtree"] = Field(
        "auto", description="neighbour search: scan order (ring x azimuth, O(N)) when rings are known, else k-d tree"
    )
    dpmeans_lambda_m: float = Field(0.45, gt=0, description="dp-means splits clusters wider than one person")
    split_min_width_m: float = Field(0.7, gt=0, description="only clusters at least this wide are split")
    min_points: int = Field(10, ge=1, description="smaller clusters are dropped")
    max_points: int = Field(4096, ge=1, description="larger clusters are dropped")
    min_height_m: float = Field(0.3, ge=0, description="cluster box height range")
    max_height_m: float = Field(2.3, gt=0)
    max_width_m: float = Field(1.2, gt=0, description="largest horizontal extent of a cluster box")
    min_top_m: float = Field(
        0.6,
        ge=0,
        description="a cluster's top stands at least this high above the ground (a person's, seen at any range)",
    )
    min_thickness_m: float = Field(
        0.012,
        ge=0,
        description="clusters of 30 points or more whose horizontal section lies closer than this (RMS) to a line are "
        "walls or panels, not bodies",
    )


class ClassifierConfig(Strict):
    checkpoint: str = Field("", description="CNN checkpoint file; empty: the one shipped with lopf")
    threshold: float = Field(0.5, gt=0, lt=1, description="person when the CNN's person probability exceeds this")
    grid: tuple[int, int, int] = Field((8, 8, 4), description="the checkpoint's f5 voxel grid must be this")
    threads: int = Field(1, ge=1, description="torch threads")


class VizConfig(Strict):
    color_by: Literal["height", "intensity", "ring"] = Field("height", description="point colours in rerun")
    point_radius_m: float = Field(0.02, gt=0, description="point size in rerun")


class LopfConfig(Strict):
    source: SourceConfig = Field(default_factory=SourceConfig)
    roi: RoiConfig = Field(default_factory=RoiConfig)
    ground: GroundConfig = Field(default_factory=GroundConfig)
    outliers: OutlierConfig = Field(default_factory=OutlierConfig)
    clustering: ClusterConfig = Field(default_factory=ClusterConfig)
    classifier: ClassifierConfig = Field(default_factory=ClassifierConfig)
    viz: VizConfig = Field(default_factory=VizConfig)


def load_config(path: str | Path | None = None, overrides: dict | None = None) -> LopfConfig:
    """The defaults, updated by a YAML file of overrides and then by `overrides` (a nested dict)."""
    data: dict = {}
    where = "defaults"
    if path is not None:
        where = str(path)
        try:
            data = yaml.safe_load(Path(path).read_text()) or {}
        except OSError as err:
            raise ConfigError(f"{path}: cannot read config: {err.strerror or err}") from None
        except yaml.YAMLError as err:
            raise ConfigError(f"{path}: not valid YAML: {_yaml_reason(err)}") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: a config file must be a mapping of sections, got {type(data).__name__}")
    if overrides:
        data = _merge(data, overrides)
        where = f"{where} + command-line options"
    try:
        return LopfConfig.model_validate(data)
    except ValidationError as err:
        raise ConfigError(f"{where}: {_first_problem(err)}") from None


def dump_config(cfg: LopfConfig) -> str:
    """YAML of every key, each with its description as a comment."""
    lines = ["# lopf configuration: every key with its default. A config file needs only the keys it changes."]
    for section in type(cfg).model_fields:
        lines.append(f"{section}:")
        model = getattr(cfg, section)
        for key, info in type(model).model_fields.items():
            value = yaml.safe_dump(getattr(model, key), default_flow_style=True).strip()
            value = value.removesuffix("\n...").removesuffix(" ...").strip()
            comment = f"  # {info.description}" if info.description else ""
            lines.append(f"  {key}: {value}{comment}")
    return "\n".join(lines) + "\n"


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _first_problem(err: ValidationError) -> str:
    e = err.errors()[0]
    key = ".".join(str(p) for p in e["loc"])
    if e["type"] == "extra_forbidden":
        return f"unknown key '{key}'" + _allowed(e["loc"])
    msg = e["msg"].removeprefix("Value error, ")
    return f"{key}: {msg} (got {e.get('input')!r})"


def _allowed(loc: tuple) -> str:
    model: type[BaseModel] = LopfConfig
    for part in loc[:-1]:
        annotation = model.model_fields[part].annotation
        if not (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
            return ""
        model = annotation
    return f"; allowed here: {', '.join(model.model_fields)}"


def _yaml_reason(err: yaml.YAMLError) -> str:
    mark = getattr(err, "problem_mark", None)
    problem = getattr(err, "problem", None) or str(err)
    return f"{problem} at line {mark.line + 1}" if mark else problem
