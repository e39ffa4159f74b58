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
    max_range_m: float = Field(
        32.0, gt=0, description="farther points are dropped (a VLP-16 puts two rings on a person out to about 30 m)"
    )
    max_height_m: float = Field(2.4, gt=0, description="points higher above the ground plane are dropped")


class GroundConfig(Strict):
    distance_m: float = Field(0.12, gt=0, description="RANSAC inlier distance to the plane")
    distance_per_m: float = Field(0.008, ge=0, description="the inlier distance grows by this per metre of range")
    iterations: int = Field(50, ge=1, description="RANSAC hypotheses per frame")
    sample: int = Field(2000, ge=50, description="candidate points each hypothesis is scored on")
    candidate_range_m: float = Field(15.0, gt=0, description="the plane is fitted on points within this range")
    below_sensor_m: float = Field(0.3, ge=0, description="... and at least this far below the sensor")
    prior_band_m: float = Field(
        0.3, gt=0, description="with last frame's plane, half the hypotheses come from within this of it"
    )
    max_tilt_deg: float = Field(25.0, gt=0, le=80, description="a plane tilted more from the sensor's z is rejected")
    cell_m: float = Field(0.25, gt=0, description="candidates lie in squares of this size on the ground ...")
    flat_m: float = Field(
        0.15,
        ge=0,
        description="... whose points, at any height, span less than this in z (walls, boxes and bushes do not; "
        "indoors the walls' lower rings outnumbered the floor and drew the plane 0.4-0.5 m up; 0: any square)",
    )
    below_m: float = Field(0.25, gt=0, description="a hypothesis is scored by its inliers less, for each candidate ...")
    below_weight: float = Field(
        10.0,
        ge=0,
        description="... this far below it, this many (the ground is the lowest surface: only noise lies under it)",
    )
    low_share: float = Field(
        0.25, gt=0, le=1, description="half the hypotheses come from this lowest share of the candidates"
    )


class OutlierConfig(Strict):
    enabled: bool = Field(True, description="statistical outlier removal on the non-ground points")
    neighbours: int = Field(3, ge=1, description="m: mean distance to the m nearest neighbours")
    std_ratio: float = Field(1.0, gt=0, description="outlier when that mean exceeds mu + std_ratio sigma")
    relative: bool = Field(True, description="divide that mean by the scan's spacing at the point's range")
    max_range_m: float = Field(
        10.0,
        ge=0,
        description="farther points are all kept: there a person's rings hold a few points each, too few for the "
        "statistic, which took half of every body beyond 15 m (0: every point is tested, the paper)",
    )


class ClusterConfig(Strict):
    tolerance_m: float = Field(0.25, gt=0, description="Euclidean clustering: points closer than this connect")
    tolerance_per_m: float = Field(0.04, ge=0, description="... or closer than this times their range")
    neighbours: Literal["auto", "scan", "kdtree"] = Field(
        "auto", description="neighbour search: scan order (ring x azimuth, O(N)) when rings are known, else k-d tree"
    )
    dpmeans_lambda_m: float = Field(0.45, gt=0, description="dp-means splits clusters wider than one person")
    split_min_width_m: float = Field(0.7, gt=0, description="only clusters at least this wide are split")
    dpmeans_merge_m: float = Field(
        0.38,
        ge=0,
        description="dp-means centres closer than this are one person cut in two (two people's centres stand a "
        "body's width apart; 0: never merged)",
    )
    join_m: float = Field(
        0.0,
        ge=0,
        description="clusters whose centres stand closer than this on the ground are one body cut in two (legs "
        "below torso, a split that left two pieces side by side) and are joined, where the whole still fits the size "
        "limits (0: never joined; 0.38 measured)",
    )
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
    max_top_m: float = Field(
        2.2,
        gt=0,
        description="a cluster's top stands at most this high above the ground (taller: a pole, a tree or a wall "
        "that the region of interest cut, not a person)",
    )
    min_thickness_m: float = Field(
        0.012,
        ge=0,
        description="clusters of 30 points or more whose horizontal section lies closer than this (RMS) to a line are "
        "walls or panels, not bodies",
    )
    retry_factor: float = Field(
        0.6,
        ge=0,
        lt=1,
        description="a cluster too large (over twice max_points) or too wide (for two people side by side) to hold "
        "people is clustered again with both tolerances times this (0: such a cluster is dropped whole): a person "
        "who stands beside a wall joins it at the full tolerance. The pieces are filtered and scored as any cluster, "
        "but are no person detections: only the target's track may take them, so the target beside a wall stays "
        "tracked while the wall's door frames and corners start no track",
    )


class ClassifierConfig(Strict):
    checkpoint: str = Field("", description="CNN checkpoint file; empty: the one shipped with lopf")
    threshold: float = Field(0.5, gt=0, lt=1, description="person when the CNN's person probability exceeds this")
    grid: tuple[int, int, int] = Field((8, 8, 4), description="the checkpoint's f5 voxel grid must be this")
    threads: int = Field(1, ge=1, description="torch threads")
    min_visible_fraction: float = Field(
        0.4,
        ge=0,
        lt=1,
        description="a cluster shorter than this share of what the sensor would show of a person "
        "`visible_height_m` tall standing at its range (its beams' reach above and below at that range, less one gap "
        "between beams) is no person, whatever the CNN says: a box, a chair back or a table edge at 3 m shows 0.4 m "
        "where a person shows 1.3 m. It stays a candidate cluster (a weak one may keep a track alive) (0: off)",
    )
    visible_height_m: float = Field(1.5, gt=0, description="... (m)")


class OdometryConfig(Strict):
    mode: Literal["auto", "none", "truth", "kiss_icp", "poses"] = Field(
        "auto",
        description="sensor poses: auto (the source's when it has them, else fixed) | none (fixed) | truth | "
        "kiss_icp | poses (a file)",
    )
    poses_file: str = Field("", description="mode poses: a TUM (stamp x y z qx qy qz qw) or KITTI (3x4) poses file")
    voxel_size_m: float = Field(0.5, gt=0, description="kiss_icp: voxel size of its map")
    max_points_per_voxel: int = Field(
        20,
        ge=1,
        description="kiss_icp: points its map keeps in a voxel (fewer: a registration costs less; configs/outdoor.yaml "
        "keeps 5)",
    )
    min_range_m: float = Field(0.8, ge=0, description="kiss_icp: closer points are not registered (the robot)")
    max_range_m: float = Field(
        30.0,
        gt=0,
        description="kiss_icp: farther points are not registered (keep it within roi.max_range_m: beyond it the "
        "detector tells no ground, and a VLP-16's -1° ring meets open ground about 50 m out; 60 m: 2-3 m drift "
        "over campus-follow's 3 minutes instead of 1.2-1.3 m)",
    )
    deskew: bool = Field(
        True,
        description="kiss_icp: undo the motion within a sweep, to its first point (the frame's stamp), with the mean "
        "motion of the last three frames (needs per-point times)",
    )
    ground: Literal["keep", "drop"] = Field(
        "drop",
        description="kiss_icp: register the points the detector calls ground (keep) or not (drop): a spinning "
        "LiDAR's rings on the ground move with it, so they hold the estimate back (outdoors, where they are most "
        "of a scan, KISS-ICP saw half the distance driven)",
    )
    drop_people: bool = Field(
        False,
        description="kiss_icp: leave the points of the people the detector found out of the registration (they "
        "move, and a person close by is a large share of a scan; off: on the simulated suite it did not help)",
    )
    level: bool = Field(
        True,
        description="kiss_icp: level each part of a sweep by the ground under it before registering (a legged "
        "robot's roll and pitch change by degrees within a sweep, which registration cannot follow)",
    )
    min_points: int = Field(300, ge=10, description="kiss_icp: a frame with fewer points is a failed frame")
    max_jump_m: float = Field(
        2.0,
        gt=0,
        description="kiss_icp: a frame whose pose is this far from the motion so far is a failed frame (a gross "
        "check: KISS-ICP's single-frame steps are noisy by up to 0.3 m, and a restart keeps its error)",
    )
    max_speed_mps: float = Field(
        10.0,
        gt=0,
        description="kiss_icp: a frame whose pose moved faster than this from the last one is a failed frame (no "
        "robot can; without it, accepted jumps add up, each within max_jump_m of the motion so far)",
    )
    max_turn_radps: float = Field(
        10.0,
        gt=0,
        description="kiss_icp: a frame whose pose turned faster than this from the last one is a failed frame",
    )
    background: bool | None = Field(
        None,
        description="kiss_icp: register in a separate process, off the frame loop; a frame's pose is then predicted "
        "from the last registered ones (default: on in lopf live, off elsewhere, where results must repeat)",
    )


class TrackingConfig(Strict):
    filter: Literal["ukf", "pf"] = Field("ukf", description="a filter per person: ukf | pf (particle filter)")
    motion: Literal["cv", "ct"] = Field(
        "cv", description="ukf motion model: cv (constant velocity) | ct (coordinated turn)"
    )
    accel_noise_mps2: float = Field(1.5, gt=0, description="process noise: a person's random acceleration")
    turn_noise_radps2: float = Field(1.0, gt=0, description="ct: random turn acceleration")
    measurement_noise_m: float = Field(0.1, gt=0, description="noise of a cluster centroid as a person's position")
    centre_offset_m: float = Field(
        0.0,
        ge=0,
        le=0.5,
        description="a person's position: the cluster's centroid moved this far away from the sensor on the ground (a "
        "LiDAR sees the near side of a body only, whose points' centroid lies about 0.08 m nearer than the body's "
        "centre; 0: the centroid, as the paper)",
    )
    particles: int = Field(300, ge=10, le=100000, description="pf: particles per person")
    appearance_sigma: float = Field(0.25, gt=0, description="pf: spread of the Hellinger distance of a good fit")
    appearance_weight: float = Field(1.0, ge=0, description="pf: weight of appearance in the association cost")
    gate_chi2: float = Field(9.21, gt=0, description="association gate on the squared Mahalanobis distance (99%)")
    weak_gate_chi2: float = Field(5.99, gt=0, description="... for weak clusters (95%)")
    max_gate_m: float = Field(1.5, gt=0, description="and never farther than this")
    cost: Literal["mahalanobis", "likelihood"] = Field(
        "mahalanobis",
        description="association cost: the squared Mahalanobis distance, or the negative log-likelihood (that plus "
        "ln |S| / |R|, at most half the gate: an uncertain track, coasting, pays for its spread and no longer takes "
        "from a confident one a detection both could explain, yet can still take its own person back)",
    )
    cascade: Literal["none", "confirmed", "tracked"] = Field(
        "confirmed",
        description="association in stages: none (one assignment over all tracks), confirmed (confirmed tracks "
        "first, then lost and tentative ones take what is left), tracked (confirmed and lost tracks first, then "
        "tentative ones): a track born a few frames ago, with its wide gate, no longer takes from an established "
        "one a person that steps out of the established track's gate",
    )
    own_chi2: float = Field(
        2.0,
        ge=0,
        description="a detection this close (squared Mahalanobis) to one confirmed track and no other is that "
        "track's alone: another track does not take it, however the rest is assigned (0: off)",
    )
    hidden_cost: float = Field(
        6.0,
        ge=0,
        description="a track whose prediction lies behind a confirmed track's (seen from the sensor) pays this much "
        "more to take the one cluster in the gate of the track in front: the one in front is the one seen (0: off)",
    )
    weak_score: float = Field(
        0.1,
        gt=0,
        le=1,
        description="clusters above this person probability may keep a confirmed track alive (1: never)",
    )
    fragment_ratio: float = Field(
        0.0,
        ge=0,
        lt=1,
        description="a detection within fragment_m of one a confirmed track took, with fewer than this share of its "
        "points, is a piece of that person: it starts no track (0: off, the default: a person half hidden behind "
        "another looks the same)",
    )
    fragment_m: float = Field(0.5, gt=0, description="... (the distance between the two centroids)")
    twin_m: float = Field(
        0.6,
        ge=0,
        description="a person detection no track took, this close to a confirmed track's prediction, is that "
        "person (a piece of a split cluster, or a step past the gate): it starts no track, and a track that took "
        "nothing takes it (0: off)",
    )
    confirm_hits: int = Field(3, ge=1, description="a tentative track is confirmed after this many detections")
    tentative_timeout_s: float = Field(0.3, gt=0, description="a tentative track not seen for this long is removed")
    lost_after_s: float = Field(0.35, gt=0, description="a confirmed track not seen for this long is lost")
    remove_after_s: float = Field(3.0, gt=0, description="a lost track not seen for this long is removed")
    max_predict_s: float = Field(1.0, gt=0, description="a gap between frames longer than this is predicted as this")
    max_tracks: int = Field(64, ge=1, description="at most this many tracks (a frame full of detections)")


class TargetConfig(Strict):
    select: Literal["auto", "position", "id"] = Field(
        "auto", description="auto (nearest person ahead) | position (target.at) | id (target.id)"
    )
    at: tuple[float, float] | None = Field(None, description="position: x, y in the first sensor frame (m)")
    id: int | None = Field(None, ge=1, description="id: the track id to follow")
    select_radius_m: float = Field(1.0, gt=0, description="position: the person must be this close to the point")
    grab_range_m: float = Field(3.0, gt=0, description="auto: the person must be this close ...")
    grab_bearing_deg: float = Field(45.0, gt=0, le=180, description="... and this far off the sensor's x axis at most")
    grab_bearing_weight: float = Field(
        1.0,
        ge=0,
        description="... the nearest such, each distance times 1 + this x bearing / grab_bearing_deg (0: the nearest)",
    )
    gate_m: float = Field(1.0, gt=0, description="the target's track must stay this close to its smoothed prediction")
    gate_growth_mps: float = Field(0.8, ge=0, description="while lost, the gate grows this much per second ...")
    max_gate_m: float = Field(4.0, gt=0, description="... up to this; then the whole scene is searched")
    coast_s: float = Field(
        1.0,
        ge=0,
        description="while lost, the gate's centre moves on with the target's last velocity this long, then stays",
    )
    reacquired_s: float = Field(1.0, ge=0, description="the state stays 'reacquired' this long after a recapture")
    reid_threshold: float = Field(0.0, description="the re-identifier's decision value a candidate must exceed")
    reid_other_margin: float = Field(
        1.0, ge=0, description="... by this much more for a person seen beside the target while it was tracked"
    )
    reid_relax: float = Field(
        1.0, ge=0, description="a newcomer this far below the threshold, and this far above every other candidate ..."
    )
    relaxed_after_s: float = Field(0.5, ge=0, description="... on average over this long, is taken back too")
    reid_reject: float = Field(
        2.0, ge=0, description="the target's own track coming back is refused this far below the threshold ..."
    )
    reid_reject_frames: int = Field(5, ge=1, description="... and, refused this many frames running, is someone else")
    reid_swap_margin: float = Field(
        1.0,
        ge=0,
        description="the own track coming back beside someone who passed close by while the target was lost is "
        "not taken while another track in the gate scores above the threshold and this much higher (the two may "
        "have swapped where they met); that track is taken instead, by the bar of the re-identifier's recapture "
        "(0: never)",
    )
    alone_return_s: float = Field(
        2.0,
        ge=0,
        description="the target's own track, back within this long with nobody else near it since it was lost, is "
        "taken back without the re-identifier (no one it could have swapped onto); so is a track born inside the "
        "gate up to 0.5 s before the loss or since (the target's track started anew: a person who turned on the "
        "spot)",
    )
    births_in_gate: bool = Field(
        True,
        description="while lost, a track born inside the gate up to 0.5 s before the loss or since stays inside it "
        "for the re-identifier wherever it walks (the gate's centre coasts on the target's last velocity, the wrong "
        "way when they turned hidden, and the person outwalks its growth)",
    )
    other_min_m: float = Field(
        0.5,
        ge=0,
        description="a confirmed track seen this far from the target's at least once, while it is tracked, is "
        "someone else (nearer: perhaps a second track on the target itself)",
    )
    confident_separation_m: float = Field(
        1.0, gt=0, description="re-identifier samples only while nobody else is this close to the target"
    )
    encounter_m: float = Field(
        0.0,
        ge=0,
        description="someone who comes this close to the tracked target may have swapped tracks with them ... "
        "(0, the default: never checked; the paper consults the re-identifier only while the target is lost, and "
        "this check consults it while the target is tracked, e.g. 0.5)",
    )
    encounter_apart_m: float = Field(0.8, gt=0, description="... once the two stand this far apart again ...")
    encounter_frames: int = Field(
        3, ge=1, description="... the re-identifier's verdicts on both over this many frames ..."
    )
    encounter_margin: float = Field(
        1.0, ge=0, description="... move the target to the other track if its mean verdict is this much higher"
    )
    encounter_window_s: float = Field(3.0, gt=0, description="... within this long of the encounter")
    merge_m: float = Field(
        0.35,
        ge=0,
        description="another person's track that took nothing this close to the target's (their clusters merged) "
        "starts a check of the split ... (0: never checked)",
    )
    merge_seen_m: float = Field(
        0.35,
        ge=0,
        description="... and so does one that took a detection this close (two clusters side by side can be handed "
        "over crosswise too; 0: only tracks that took nothing)",
    )
    merge_apart_m: float = Field(
        0.5, gt=0, description="... once that track, or one born since, stands this far apart ..."
    )
    merge_margin_m: float = Field(
        0.5,
        ge=0,
        description="... the pairing of the two tracks with the two people's motion before the merge that fits "
        "this much better (summed distances) decides which is the target ...",
    )
    merge_window_s: float = Field(3.0, gt=0, description="... within this long of the merge")
    smooth_accel_noise_mps2: float = Field(1.0, gt=0, description="smoothed trajectory: random acceleration")
    smooth_measurement_noise_m: float = Field(0.08, gt=0, description="smoothed trajectory: position noise")


class ReidConfig(Strict):
    enabled: bool = Field(True, description="the online RBF-SVM re-identifier (when off: the position gate only)")
    retrain_s: float = Field(30.0, gt=0, description="retrained this often (paper: 30 s) ...")
    min_interval_s: float = Field(
        3.0,
        gt=0,
        description="... and when a new person is seen or the target is lost with samples the model has not learnt, "
        "at most this often",
    )
    min_positive: int = Field(15, ge=2, description="first trained once the target has given this many samples")
    max_samples: int = Field(300, ge=10, description="latest samples kept, of the target and of other people each")
    sample_every_s: float = Field(0.2, gt=0, description="one sample per this much time")
    shipped_weight: float = Field(0.5, ge=0, description="weight of the shipped negatives against seen people")
    C: float = Field(10.0, gt=0, description="SVM regularisation")
    cue_weight: float = Field(
        8.0, gt=0, description="weight of the identity cues (height, width, clothes) against shape"
    )
    across_views: bool = Field(
        True,
        description="a candidate walking a way the target was not seen walking (toward the sensor, not away) may "
        "also pass by a second model, without the cues that change between front and back",
    )
    view_min_samples: int = Field(5, ge=1, description="... seen walking that way in at least this many samples")
    standing_mps: float = Field(0.3, ge=0, description="... slower than this: standing, facing unknown")
    background: bool = Field(True, description="train in a background thread")
    activation_s: float = Field(0.5, ge=0, description="a model trained at sensor time t is used from t + this")


class FollowingConfig(Strict):
    distance_m: float = Field(1.5, gt=0, description="keep the target this far ahead ...")
    distance_deadband_m: float = Field(0.2, ge=0, description="... give or take this (no forward command inside)")
    bearing_deadband_deg: float = Field(10.0, ge=0, description="no turn while the target is this close to ahead")
    max_forward_bearing_deg: float = Field(45.0, gt=0, description="no forward motion while the target is farther off")
    k_distance: float = Field(1.0, gt=0, description="forward speed per metre of distance error (1/s)")
    k_bearing: float = Field(2.0, gt=0, description="turn rate per radian of bearing (1/s)")
    max_speed_mps: float = Field(1.5, ge=0, description="speed limit")
    max_reverse_mps: float = Field(
        0.0,
        ge=0,
        description="backing away from a target that comes too close, while it is within max_forward_bearing_deg of "
        "ahead; the safety corridor behind caps it as the one ahead caps the forward speed (0: never)",
    )
    max_turn_radps: float = Field(1.2, ge=0, description="turn-rate limit")
    max_accel_mps2: float = Field(1.5, gt=0, description="acceleration limit")
    max_decel_mps2: float = Field(
        1.5, gt=0, description="braking limit (a base may brake harder than it sets off; its own limit still applies)"
    )
    max_turn_accel_radps2: float = Field(3.0, gt=0, description="turn acceleration limit")
    stale_s: float = Field(0.3, gt=0, description="zero command when the newest data is older than this")
    corridor_length_m: float = Field(
        0.6, ge=0, description="safety stop: no forward motion while non-ground points lie this far ahead (0: none) ..."
    )
    corridor_reaction_s: float = Field(
        0.2,
        ge=0,
        description="... and farther ones slow the robot to a speed from which it stops that short of them: what it "
        "covers in this time (a sweep and the pipeline's latency) and then braking at max_decel_mps2 ...",
    )
    corridor_width_m: float = Field(0.7, gt=0, description="... in a corridor this wide ...")
    corridor_curved: bool = Field(
        False,
        description="... that bends along the arc from the robot to the target (the path it drives to them; "
        "false: straight ahead) ...",
    )
    corridor_z_m: tuple[float, float] = Field(
        (-0.7, 0.9), description="... between these heights in the sensor frame (m) ..."
    )
    corridor_min_points: int = Field(5, ge=1, description="... at least this many (noise is not an obstacle)")
    target_clearance_m: float = Field(0.5, ge=0, description="points this close to the target are the target")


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
    odometry: OdometryConfig = Field(default_factory=OdometryConfig)
    tracking: TrackingConfig = Field(default_factory=TrackingConfig)
    target: TargetConfig = Field(default_factory=TargetConfig)
    reid: ReidConfig = Field(default_factory=ReidConfig)
    following: FollowingConfig = Field(default_factory=FollowingConfig)
    viz: VizConfig = Field(default_factory=VizConfig)

    @field_validator("odometry", mode="before")
    @classmethod
    def _odometry_shorthand(cls, v):
        return {"mode": v} if isinstance(v, str) else v  # `odometry: kiss_icp`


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
