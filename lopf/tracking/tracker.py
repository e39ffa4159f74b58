"""Multi-person tracking in the world frame (paper §III-B): a filter per person (UKF, or particle filter), one
global-nearest-neighbour assignment per frame over gated Mahalanobis costs, and the track lifecycle
tentative -> confirmed -> lost -> removed, with ids from the tracker's own counter. With `cascade` the assignment
runs in stages, established tracks first (DeepSORT's matching cascade): a track born a few frames ago, whose gate is
wide, takes only what those left.

A confirmed track that no person detection matched may take a weaker cluster (person probability above
`weak_score`) inside its gate: a person the classifier doubts for a frame, or one standing still against a
wall, keeps their track; such updates never confirm a track, nor bring a lost one back. A person detection
that no track took, within `fragment_m` of one a confirmed track took and with under `fragment_ratio` of its
points, is a piece of that person (an arm split off the body) and starts no track; this is off by default
(`fragment_ratio` 0), since a person half hidden behind another looks the same. An unmatched person detection
within `twin_m` of a confirmed track's prediction starts no track either: closer than two bodies can stand, it is
that person, split in two clusters or stepping past a gate the filter drew too tight; a track that took nothing
takes it. A track whose prediction lies behind a confirmed track's, seen from the sensor, pays `hidden_cost` more
for the one cluster in the gate of the track in front: a person behind another is seldom seen, and their coasting
track, its gate grown wide, would otherwise take the detection of the person in view. Pieces of a cluster clustered
again (`clustering.retry_factor`: the target beside a wall, or the wall's door frames) start no track; only the
target's track may take one, when nothing else updated it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lopf.tracking.association import assign, hidden_by, mahalanobis2
from lopf.types import Detection, Track, TrackState


@dataclass
class TrackRecord:
    track_id: int
    state: TrackState
    born_ns: int
    last_hit_ns: int  # last update by a person detection
    last_update_ns: int  # last update by any cluster
    hits: int = 1
    z_m: float = 0.0  # height of the centroid in the world frame
    detection: Detection | None = None  # this frame's detection (sensor frame), None when not updated
    detection_world: np.ndarray | None = None
    weak: bool = False  # this frame's update came from a weak cluster
    coexisted: set[int] = field(default_factory=set)  # not used by the tracker (the target's bookkeeping)


@dataclass
class Observation:
    """A cluster for the tracker: its position in the world frame and the detection it came from."""

    xy: np.ndarray
    z: float
    detection: Detection
    appearance: np.ndarray | None = None


def appearance_vector(d: Detection) -> np.ndarray | None:
    """The particle filter's appearance of a detection: its intensity bands and its f3 shape histogram."""
    if d.intensity_hist is None or d.features is None:
        return None
    return np.concatenate([d.intensity_hist, d.features[2 : 2 + 98]])


HIDDEN_AHEAD_M = 0.15  # a track whose prediction lies behind a confirmed track's, at least this much farther ...
HIDDEN_WIDTH_M = 0.4  # ... and less than this across the line of sight, is hidden by it (hidden_cost)

# the tracks assigned in the first stage, by `cascade` (the tracker keeps no removed track between frames)
FIRST_STAGE = {
    "none": {TrackState.TENTATIVE, TrackState.CONFIRMED, TrackState.LOST},
    "confirmed": {TrackState.CONFIRMED},
    "tracked": {TrackState.CONFIRMED, TrackState.LOST},
}


class Tracker:
    def __init__(self, cfg):
        from lopf.tracking.pf import ParticleBank
        from lopf.tracking.ukf import UkfBank, make_model

        self.cfg = cfg
        if cfg.filter == "ukf":
            self.bank = UkfBank(
                make_model(cfg.motion, cfg.accel_noise_mps2, cfg.turn_noise_radps2), cfg.measurement_noise_m, 0.15
            )
        else:
            self.bank = ParticleBank(
                cfg.particles, cfg.accel_noise_mps2, cfg.measurement_noise_m, 0.15, cfg.appearance_sigma
            )
        self.tracks: list[TrackRecord] = []
        self.next_id = 1
        self.last_ns: int | None = None
        self.sensor_xy: np.ndarray | None = None  # this frame's sensor position (world frame), when known
        self._weak_xy = np.zeros((0, 2))  # this frame's weak clusters (world frame)
        self.dropped_births = 0  # detections not given a track because max_tracks was reached

    def reset(self) -> None:
        self.__init__(self.cfg)

    def step(
        self,
        stamp_ns: int,
        people: list[Observation],
        weak: list[Observation],
        sensor_xy: np.ndarray | None = None,
        pieces: list[Observation] | None = None,
        piece_track: int | None = None,
    ) -> list[Track]:
        """One frame: predict to its time, associate, update, manage the lifecycle. `sensor_xy`: where the sensor
        stands (world frame; None: not known, and no track counts as hidden). `pieces`: pieces of clusters
        clustered again that the network calls people, which only track `piece_track` (the target's) may take.
        Returns the live tracks."""
        cfg = self.cfg
        self.sensor_xy = None if sensor_xy is None else np.asarray(sensor_xy, dtype=float)[:2]
        self._weak_xy = np.array([o.xy for o in weak]).reshape(-1, 2)
        dt = 0.0 if self.last_ns is None else (stamp_ns - self.last_ns) * 1e-9
        self.last_ns = stamp_ns
        for t in self.tracks:
            t.detection, t.detection_world, t.weak = None, None, False
        if dt > 0:
            self.bank.predict(min(dt, cfg.max_predict_s))
        # 1) person detections: one optimal assignment over the gated costs (with a cascade, the established tracks
        # first, and the rest then among what those left)
        stage1 = [t.state in FIRST_STAGE[cfg.cascade] for t in self.tracks]
        matched = self._associate(people, stage1, cfg.gate_chi2, stamp_ns)
        unmatched = [j for j in range(len(people)) if j not in matched.values()]
        # 1b) a person detection no track took, right beside a confirmed track, is that person: a piece of them
        # when the track took another detection (the cluster split), their new position when it took none (the
        # person sped up past the gate); it starts no track of its own
        if cfg.twin_m > 0 and unmatched:
            unmatched = self._twins(people, unmatched, matched, stamp_ns)
        # 1c) the cascade's second stage: the other tracks among the detections left
        if cfg.cascade != "none" and unmatched:
            rest = [not e for e in stage1]
            everyone = self._candidates(people)  # the particle filter weighs its particles on all of them
            sub = self._associate([people[j] for j in unmatched], rest, cfg.gate_chi2, stamp_ns, candidates=everyone)
            taken = {unmatched[c] for c in sub.values()}
            matched.update({r: unmatched[c] for r, c in sub.items()})
            unmatched = [j for j in unmatched if j not in taken]
        # 2) confirmed tracks left over may take a weak cluster inside a tighter gate (a lost one may not: coasting,
        # it would be revived by whatever object its prediction runs into)
        took_weak: dict = {}
        if weak and cfg.weak_score < 1:
            eligible = [t.state == TrackState.CONFIRMED and i not in matched for i, t in enumerate(self.tracks)]
            took_weak = self._associate(weak, eligible, cfg.weak_gate_chi2, stamp_ns, is_weak=True)
        # 2b) the target's track, confirmed or lost, that took nothing may take a piece of a cluster clustered again
        # (clustering.retry_factor): the target standing beside a wall, one cluster with it at the full tolerance.
        # Nobody else's track takes them, and they start none: most are the wall's own door frames and corners
        if pieces and piece_track is not None:
            eligible = [
                t.track_id == piece_track
                and t.state != TrackState.TENTATIVE
                and i not in matched
                and i not in took_weak
                for i, t in enumerate(self.tracks)
            ]
            self._associate(pieces, eligible, cfg.gate_chi2, stamp_ns, is_weak=True)
        self.bank.end_frame()
        # 3) births from the person detections no track took, but for pieces of a person a confirmed track took
        # (an arm split off the body: its own track would compete with the person's)
        unmatched = [j for j in unmatched if not self._fragment(people[j], people, matched)]
        for j in unmatched:
            if len(self.tracks) >= cfg.max_tracks:
                self.dropped_births += 1
                continue
            o = people[j]
            self.bank.add(o.xy, o.appearance)
            self.tracks.append(
                TrackRecord(
                    self.next_id,
                    TrackState.TENTATIVE,
                    stamp_ns,
                    stamp_ns,
                    stamp_ns,
                    z_m=o.z,
                    detection=o.detection,
                    detection_world=np.array([*o.xy, o.z]),
                )
            )
            self.next_id += 1
        # 4) lifecycle
        for t in self.tracks:
            since_hit = (stamp_ns - t.last_hit_ns) * 1e-9
            since_update = (stamp_ns - t.last_update_ns) * 1e-9
            if t.state == TrackState.TENTATIVE:
                if t.hits >= cfg.confirm_hits:
                    t.state = TrackState.CONFIRMED
                elif since_hit > cfg.tentative_timeout_s:
                    t.state = TrackState.REMOVED
            elif t.state == TrackState.CONFIRMED and since_update > cfg.lost_after_s:
                t.state = TrackState.LOST
            elif t.state == TrackState.LOST:
                if since_update <= cfg.lost_after_s:
                    t.state = TrackState.CONFIRMED
                elif since_update > cfg.remove_after_s:
                    t.state = TrackState.REMOVED
        alive = np.array([t.state != TrackState.REMOVED for t in self.tracks], dtype=bool)
        if len(alive) and not alive.all():
            self.bank.keep(alive)
            self.tracks = [t for t, a in zip(self.tracks, alive, strict=True) if a]
        return self.output()

    @staticmethod
    def _candidates(obs: list[Observation]) -> tuple[np.ndarray, np.ndarray | None]:
        """Positions (D, 2) and appearances (D, A) or None of observations."""
        apps = [o.appearance for o in obs]
        return np.array([o.xy for o in obs]), (np.array(apps) if all(a is not None for a in apps) else None)

    def _associate(
        self, obs: list[Observation], eligible: list[bool], chi2: float, stamp_ns: int, is_weak=False, candidates=None
    ) -> dict:
        """Assign observations to eligible tracks and update those; returns {track row: observation index}.
        `candidates`: positions and appearances of the frame's observations the filter weighs its update on (the
        particle filter; default those of `obs`)."""
        if not obs or not self.tracks or not any(eligible):
            return {}
        zp, S = self.bank.gating()
        z, app = self._candidates(obs)
        cost, in_gate = self._gate(z, zp, S, chi2)
        allowed = in_gate & np.asarray(eligible)[:, None]
        if self.cfg.own_chi2 > 0:  # a detection that one confirmed track explains well, and no other, is its own
            confirmed = np.array([t.state == TrackState.CONFIRMED for t in self.tracks])
            near = (cost < self.cfg.own_chi2) & allowed & confirmed[:, None]
            allowed &= ~(near.sum(axis=0) == 1)[None, :] | near
        app_cost = self.bank.appearance_cost(app) if app is not None else None
        total = cost if app_cost is None else cost + self.cfg.appearance_weight * app_cost
        if self.cfg.cost == "likelihood":
            # the Gaussian's normaliser, against the measurement's own, costing at most a miss: else a track that
            # coasts for a second could never pay less than a miss again, and its person came back as a new track
            r2 = self.cfg.measurement_noise_m**2
            spread = np.log(np.maximum(np.linalg.det(S), 1e-12) / r2**2)
            total = total + np.minimum(spread, chi2 / 2)[:, None]
        if self.cfg.hidden_cost > 0 and self.sensor_xy is not None and len(zp) > 1 and not is_weak:
            total = total + self.cfg.hidden_cost * self._contested(zp, S, allowed, eligible, chi2)
        pairs = assign(total, allowed, chi2 / 2)  # a pair beats two misses only within the gate
        if not pairs:
            return {}
        rows = np.array([r for r, _ in pairs])
        cols = np.array([c for _, c in pairs])
        self.bank.update(rows, z[cols], None if app is None else app[cols], candidates or (z, app))
        self._took(pairs, obs, stamp_ns, is_weak)
        return dict(pairs)

    def _gate(self, z: np.ndarray, zp: np.ndarray, S: np.ndarray, chi2: float) -> tuple[np.ndarray, np.ndarray]:
        """(T, D) squared Mahalanobis distances of positions z (D, 2) from the predictions, and whether each lies in
        the gate (under chi2, and nearer than max_gate_m)."""
        cost = mahalanobis2(z, zp, S)
        diff = z[None] - zp[:, None]
        dist = np.sqrt(diff[..., 0] ** 2 + diff[..., 1] ** 2)
        return cost, (cost < chi2) & (dist < self.cfg.max_gate_m)

    def _contested(self, zp: np.ndarray, S: np.ndarray, allowed: np.ndarray, eligible: list[bool], chi2: float):
        """(T, D) booleans: track i's prediction lies behind an eligible confirmed track's, and detection j is the
        one cluster in that track's gate (weak clusters counted). A person behind another is seldom seen, so the one
        cluster there is more likely the person in front: in the likelihood's terms the hidden track's chance of
        being detected is low (0.3 against 0.9: 2 ln(0.7 / 0.3) - 2 ln(0.1 / 0.9) = 6.1 more for a pair). Where the
        track in front has a cluster of its own besides, the other one is the hidden person showing."""
        front = np.array([t.state == TrackState.CONFIRMED for t in self.tracks]) & np.asarray(eligible)
        front &= allowed.sum(axis=1) == 1
        if not front.any():  # the cascade's second stage has no confirmed track
            return np.zeros(allowed.shape, dtype=bool)
        if len(self._weak_xy):
            front &= ~self._gate(self._weak_xy, zp, S, chi2)[1].any(axis=1)
        hides = hidden_by(self.sensor_xy, zp, HIDDEN_AHEAD_M, HIDDEN_WIDTH_M) & front[None, :]  # [i, k]: k hides i
        return (hides.astype(np.int32) @ allowed.astype(np.int32)) > 0

    def _took(self, pairs, obs: list[Observation], stamp_ns: int, is_weak: bool = False) -> None:
        """The records of tracks that took observations this frame: pairs (track row, observation index)."""
        for r, c in pairs:
            t, o = self.tracks[r], obs[c]
            t.last_update_ns = stamp_ns
            t.z_m = o.z
            t.detection, t.detection_world, t.weak = o.detection, np.array([*o.xy, o.z]), is_weak
            if not is_weak:
                t.hits += 1
                t.last_hit_ns = stamp_ns

    def _twins(self, people: list[Observation], unmatched: list[int], matched: dict, stamp_ns: int) -> list[int]:
        """Of the unmatched person detections, those that start tracks: not within `twin_m` of a confirmed
        track's prediction. A confirmed track that took nothing takes the nearest such detection."""
        confirmed = [i for i, t in enumerate(self.tracks) if t.state == TrackState.CONFIRMED]
        if not confirmed:
            return unmatched
        zp, _ = self.bank.gating()
        z = np.array([people[j].xy for j in unmatched])
        d = np.linalg.norm(z[:, None] - zp[confirmed][None], axis=2)  # (unmatched, confirmed)
        near = d.min(axis=1) < self.cfg.twin_m
        take: dict[int, int] = {}  # track row -> observation index
        for k, row in enumerate(confirmed):
            if row in matched:
                continue
            best = int(np.argmin(d[:, k]))
            if d[best, k] < self.cfg.twin_m and unmatched[best] not in take.values():
                take[row] = unmatched[best]
        if take:
            self.bank.update(np.array(list(take)), np.array([people[j].xy for j in take.values()]))
            self._took(take.items(), people, stamp_ns)
            matched.update(take)
        return [j for j, n in zip(unmatched, near, strict=True) if not n]

    def _fragment(self, o: Observation, people: list[Observation], matched: dict) -> bool:
        cfg = self.cfg
        if cfg.fragment_ratio <= 0:
            return False
        for r, j in matched.items():
            body = people[j]
            if (
                self.tracks[r].state == TrackState.CONFIRMED
                and np.linalg.norm(o.xy - body.xy) < cfg.fragment_m
                and o.detection.n_points < cfg.fragment_ratio * body.detection.n_points
            ):
                return True
        return False

    def output(self) -> list[Track]:
        pos, vel, cov = self.bank.position(), self.bank.velocity(), self.bank.covariance()
        return [
            Track(t.track_id, t.state, np.array([*pos[i], t.z_m]), vel[i].copy(), cov[i].copy())
            for i, t in enumerate(self.tracks)
        ]

    def record(self, track_id: int) -> TrackRecord | None:
        return next((t for t in self.tracks if t.track_id == track_id), None)
