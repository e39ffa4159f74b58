"""The one person to follow: selection, the position gate, lost and reacquired, and a Kalman-smoothed
trajectory.

Selection (`target.select`): `auto` grabs the nearest confirmed person ahead (within `grab_range_m` and
`grab_bearing_deg` of the sensor's x axis) as soon as one is there; `position` the confirmed person nearest to a
point given in the first sensor frame (`--target-at X,Y`); `id` a track id (`--target-id N`).

While tracking, the target's track must stay inside the gate: a circle of `gate_m` around the smoothed prediction of
where the target is. When the track is lost, removed, or leaves the gate, the target is lost; the gate then grows
with the time lost (`gate_growth_mps`, up to `max_gate_m`), its centre moving on with the target's last velocity for
`coast_s`, then staying; a confirmed person inside it, the nearest, is taken back — if the re-identifier (consulted
only now) says it is the target, or while the re-identifier has no model yet. A newcomer whose verdicts over the
last `relaxed_after_s` average a little below the threshold (`reid_relax`) is taken when that average stands out
from every other candidate's: people who come back show the side they never showed while followed. Past the gate's
largest size, the whole scene is searched with the re-identifier alone (with no model yet, the search stays within
the gate, by position). Tracks that were seen beside the target while it was tracked (at least `other_min_m` from it
once: nearer, a track may be a second one on the target itself) are other people and taken only on a clear verdict;
the target's own track, coming back, is taken unless the re-identifier rejects it (`reid_reject`,
`reid_reject_frames` frames running: a track can swap onto someone who passed close by); back within
`alone_return_s` with no other track near it since the target was lost, it is taken without asking (far away, a
person's clusters come and go, and the re-identifier, trained close up, does not know them). So is, within that
time, a track born inside the gate shortly before the loss or since, with nobody else near: the target's track
started anew (a person who turns on the spot outruns the filter's prediction, and a new track takes them up).
Neither is taken so when it stands where someone else's track, lost or gone now, was last seen lately (within
`confident_separation_m`, and nearer than the gate's centre): that person may be back on it, and the own track then
counts among the others. A track right beside the target when it was lost may have swapped with it: it is no longer
surely someone else, unless it stands between the sensor and the target (it hid the target). By position alone (no
model yet) it is taken only once the own track is gone: the two may have merged into one cluster, and the own track
come back when they part. A recapture keeps the target's id: `target_id` is the id of the first track followed.

When another person's track that took nothing stands within `merge_m` of the tracked target's (their clusters
merged: a person walking through or right past the target), the tracks may part the wrong way: the target's
track, taking what it sees, goes on with the one who hides the target. Both people's motion before the merge is
carried on, and once that track, or one born since, stands `merge_apart_m` from the target's again, the pairing
of the two tracks to the two motions that fits better by `merge_margin_m` (summed distances) decides which is the
target. This is the tracks' own evidence, their positions and motion; the re-identifier is not asked. A track
that kept its cluster within `merge_seen_m` of the target's starts the same check: two clusters side by side can be
handed over crosswise too.

With `encounter_m` (off by default), someone who came that near the tracked target is weighed against the
target's track once the two stand apart again, and the target moves to their track when the re-identifier clearly
prefers it: clusters that merged can hand the tracks over the wrong way when they part. This consults the
re-identifier while the target is tracked, which the paper does not.
"""

from __future__ import annotations

import copy

import numpy as np
from filterpy.kalman import KalmanFilter

from lopf.tracking.association import hidden_by
from lopf.tracking.reid import Reidentifier, view_of
from lopf.tracking.tracker import TrackRecord
from lopf.types import TargetState, TargetStatus, Track, TrackState

HIDE_WIDTH_M = 0.4  # a person this close to the line of sight to the target hides it ...
HIDE_AHEAD_M = 0.3  # ... when at least this much nearer to the sensor
NEAR_M = 1.0  # after a merge, a track this near to where one of the two people should be may be one of them
RESTART_BEFORE_S = 0.5  # a track born this long before the target was lost, or later, may be its track started anew


def _hides(sensor_xy: np.ndarray, xy: np.ndarray, target_xy: np.ndarray) -> bool:
    """Whether someone at `xy` stands between the sensor and the target at `target_xy` (world frame): nearer to
    the sensor along the line of sight, and close to it."""
    return bool(hidden_by(sensor_xy, np.array([target_xy, xy]), HIDE_AHEAD_M, HIDE_WIDTH_M)[0, 1])


class Smoother:
    """A constant-velocity Kalman filter (filterpy) over the target's positions: the trajectory lopf reports
    and the gate's centre."""

    def __init__(self, accel_noise: float, meas_sigma_m: float):
        self.q, self.r = accel_noise, meas_sigma_m
        self.kf: KalmanFilter | None = None

    def reset(self, xy: np.ndarray) -> None:
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.x = np.array([xy[0], xy[1], 0.0, 0.0])
        kf.P = np.diag([0.05, 0.05, 1.0, 1.0])
        kf.H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
        kf.R = np.eye(2) * self.r**2
        self.kf = kf

    def predict(self, dt: float) -> None:
        if self.kf is None or dt <= 0:
            return
        kf = self.kf
        kf.F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
        a, b, c = dt**4 / 4, dt**3 / 2, dt**2
        kf.Q = self.q**2 * np.array([[a, 0, b, 0], [0, a, 0, b], [b, 0, c, 0], [0, b, 0, c]])
        kf.predict()

    def update(self, xy: np.ndarray) -> None:
        self.kf.update(xy)

    def stop(self) -> None:
        """Predict no further motion (the velocity set to zero, its uncertainty kept)."""
        if self.kf is not None:
            self.kf.x[2:4] = 0.0

    @property
    def position(self) -> np.ndarray:
        return self.kf.x[:2].copy()

    @property
    def velocity(self) -> np.ndarray:
        return self.kf.x[2:4].copy()


class TargetManager:
    def __init__(self, cfg, reid: Reidentifier | None):
        self.cfg, self.reid = cfg, reid
        self.smoother = Smoother(cfg.smooth_accel_noise_mps2, cfg.smooth_measurement_noise_m)
        self.reset()

    def reset(self) -> None:
        self.target_id: int | None = None  # reported id (the first track followed)
        self.track_id: int | None = None  # the track followed now
        self.status = TargetStatus.NONE
        self.lost_since_ns: int | None = None
        self.reacquired_ns: int | None = None
        self.last_ns: int | None = None
        self.others: set[int] = set()  # tracks seen beside the target: not the target
        self.z_m = 0.0
        self._sensor_xy = np.zeros(2)
        self.select_point_w: np.ndarray | None = None
        self.recaptures = 0
        self._scored: dict[int, list] = {}  # while lost: track id -> [scored since, [(stamp, verdict), ...]]
        self._refused = 0  # frames in a row the re-identifier refused the own track coming back
        self._near: set[int] = set()  # while lost: tracks that came near the own track or the gate's centre
        # tracks born inside the gate lately: id -> (stamp, born where someone else's track was last seen)
        self._born: dict[int, tuple[int, bool]] = {}
        self._seen: dict[int, tuple[int, np.ndarray]] = {}  # every track's last detection lately: id -> (stamp, xy)
        self._steady: set[int] = set()  # while lost: tracks of people apart from the target, seen every frame since
        self._suspects: set[int] = set()  # while lost: tracks beside the target when it was lost (maybe swapped)
        self.verdicts: list[tuple[int, float]] = []  # this frame's re-identifier verdicts (track id, score)
        self._encounters: dict[int, list] = {}  # tracks that came near the target: id -> [since, own, theirs]
        self.corrections = 0  # times the target was moved to another track after an encounter
        self._merge: dict | None = None  # another person's track merged with the target's: the split is checked
        self.merges = 0  # times another person's track merged with the target's
        self.splits = 0  # ... and the target was moved to the other track when they split
        self.swaps_undone = 0  # the own track came back on someone else, and the target went with the other track

    def step(
        self, stamp_ns: int, records: list[TrackRecord], tracks: list[Track], T_world_sensor: np.ndarray
    ) -> TargetState:
        dt = 0.0 if self.last_ns is None else (stamp_ns - self.last_ns) * 1e-9
        self.last_ns = stamp_ns
        self.verdicts = []
        self._sensor_xy = T_world_sensor[:2, 3]
        by_id = {t.track_id: (r, t) for r, t in zip(records, tracks, strict=True)}
        if self.status == TargetStatus.NONE:
            self._select(stamp_ns, by_id, T_world_sensor)
        else:
            self.smoother.predict(dt)
            self._note_births(stamp_ns, by_id)
            if self.lost_since_ns is not None and (stamp_ns - self.lost_since_ns) * 1e-9 > self.cfg.coast_s:
                self.smoother.stop()  # lost this long: where they went is anyone's guess; the gate grows instead
            self._follow(stamp_ns, by_id, T_world_sensor[:2, 3])
        if self.reid is not None:
            self.reid.tick(stamp_ns)
        return self._state(T_world_sensor)

    # -- selection
    def _select(self, stamp_ns: int, by_id: dict, T_ws: np.ndarray) -> None:
        cfg = self.cfg
        confirmed = [(r, t) for r, t in by_id.values() if r.state == TrackState.CONFIRMED and r.detection is not None]
        pick = None
        if cfg.select == "id":
            pick = next(((r, t) for r, t in confirmed if r.track_id == cfg.id), None)
        elif cfg.select == "position":
            if self.select_point_w is None:  # the point is given in the first sensor frame
                p = np.array([cfg.at[0], cfg.at[1], 0.0, 1.0])
                self.select_point_w = (T_ws @ p)[:2]
            near = [(np.linalg.norm(t.position_m[:2] - self.select_point_w), r, t) for r, t in confirmed]
            near = [n for n in near if n[0] <= cfg.select_radius_m]
            pick = min(near, key=lambda n: n[0])[1:] if near else None
        else:
            inv = np.linalg.inv(T_ws)
            best = None
            for r, t in confirmed:
                p = inv @ np.array([*t.position_m[:2], self.z_m, 1.0])
                d, bearing = float(np.hypot(p[0], p[1])), float(np.degrees(np.arctan2(p[1], p[0])))
                # the nearest, with distance weighed by how far off ahead (two people side by side at about the
                # same range: the one in front of the robot)
                cost = d * (1.0 + cfg.grab_bearing_weight * abs(bearing) / cfg.grab_bearing_deg)
                if d <= cfg.grab_range_m and abs(bearing) <= cfg.grab_bearing_deg and (best is None or cost < best[0]):
                    best = (cost, r, t)
            pick = best[1:] if best else None
        if pick is None:
            return
        r, t = pick
        self.target_id = self.track_id = r.track_id
        self.status = TargetStatus.TRACKING
        self.smoother.reset(t.position_m[:2])
        self.z_m = t.position_m[2]

    # -- following
    def _gate_radius(self, stamp_ns: int) -> float:
        cfg = self.cfg
        if self.lost_since_ns is None:
            return cfg.gate_m
        lost_s = (stamp_ns - self.lost_since_ns) * 1e-9
        return min(cfg.gate_m + cfg.gate_growth_mps * lost_s, cfg.max_gate_m)

    def _follow(self, stamp_ns: int, by_id: dict, sensor_xy: np.ndarray) -> None:
        cfg = self.cfg
        mine = by_id.get(self.track_id)
        centre = self.smoother.position
        if self.status in (TargetStatus.TRACKING, TargetStatus.REACQUIRED):
            ok = (
                mine is not None
                and mine[0].state == TrackState.CONFIRMED
                and np.linalg.norm(mine[1].position_m[:2] - centre) <= self._gate_radius(stamp_ns) + 0.5 * cfg.gate_m
            )
            if ok:
                if (cfg.merge_m > 0 or cfg.merge_seen_m > 0) and self._after_merge(stamp_ns, mine, by_id):
                    return
                if self.reid is not None and self.cfg.encounter_m > 0 and self._after_encounter(stamp_ns, mine, by_id):
                    return
                self._update(stamp_ns, mine, by_id)
                if self.status == TargetStatus.REACQUIRED and (stamp_ns - self.reacquired_ns) * 1e-9 > cfg.reacquired_s:
                    self.status = TargetStatus.TRACKING
                return
            self.status = TargetStatus.LOST
            self.lost_since_ns = stamp_ns
            self._merge = None
            if self.reid is not None:
                self.reid.refresh()  # it is about to be consulted: let it know the target as it was until now
            self._near = self._people_near(by_id, mine, centre)
            here = centre if mine is None else mine[1].position_m[:2]
            self._steady = {  # people tracked, and apart from the target, when it was lost
                r.track_id
                for r, t in by_id.values()
                if r.track_id != self.track_id
                and r.state == TrackState.CONFIRMED
                and r.detection is not None
                and min(np.linalg.norm(t.position_m[:2] - here), np.linalg.norm(t.position_m[:2] - centre))
                >= cfg.other_min_m
            }
            if mine is not None and mine[0].state == TrackState.CONFIRMED:
                self.others.add(self.track_id)  # the track went elsewhere: whoever it follows now is not the target
            # a track right beside the target when it was lost may have swapped with it: not surely someone else;
            # one that stands between the sensor and the target hides it, and is not it
            self._suspects = set()
            for tid in self._encounters:  # someone who came near the target lately may have swapped with it
                if tid in by_id:
                    self.others.discard(tid)
                    self._suspects.add(tid)
            for r, t in by_id.values():
                near = np.linalg.norm(t.position_m[:2] - centre) < cfg.confident_separation_m
                if r.track_id != self.track_id and near and not _hides(sensor_xy, t.position_m[:2], centre):
                    self.others.discard(r.track_id)
                    self._suspects.add(r.track_id)
            return
        # lost: the own track may come back by itself, inside the gate (unless it left for someone else)
        radius = self._gate_radius(stamp_ns)
        self._near |= self._people_near(by_id, mine, centre)
        self._steady = {
            k
            for k in self._steady
            if k in by_id and by_id[k][0].state == TrackState.CONFIRMED and by_id[k][0].detection is not None
        }
        if (
            mine is not None
            and self.track_id not in self.others
            and mine[0].state == TrackState.CONFIRMED
            and mine[0].detection is not None
        ):
            inside = np.linalg.norm(mine[1].position_m[:2] - centre) <= radius
            if inside and self._theirs(mine[1].position_m[:2], centre, by_id):
                self.others.add(self.track_id)  # back where someone else vanished lately: it may have taken them up
            elif inside:
                if not self._near and (stamp_ns - self.lost_since_ns) * 1e-9 <= cfg.alone_return_s:
                    self._recapture(stamp_ns, mine, by_id)  # nobody it could have swapped onto
                    return
                # a track may swap onto a person who passed close by: the re-identifier, when it has a model,
                # must not reject the one it comes back with
                if self.reid is None or not self.reid.ready:
                    self._recapture(stamp_ns, mine, by_id)
                    return
                score, rival, rival_score = self._judge_return(mine, by_id, centre, radius)
                if rival is not None:
                    if rival[0].track_id not in self.others or rival_score > cfg.reid_threshold + cfg.reid_other_margin:
                        # the two tracks swapped where they met: the target goes with the other
                        self.others.add(self.track_id)
                        self.swaps_undone += 1
                        self._recapture(stamp_ns, rival, by_id)
                        return
                elif score > cfg.reid_threshold - cfg.reid_reject:
                    self._recapture(stamp_ns, mine, by_id)
                    return
                # not now; a partial view may score low: only a run of refusals makes it someone else
                self._refused += 1
                if self._refused >= cfg.reid_reject_frames:
                    self.others.add(self.track_id)
        cands = [(r, t) for r, t in by_id.values() if r.state == TrackState.CONFIRMED and r.detection is not None]
        if not cands:
            return
        soon = (stamp_ns - self.lost_since_ns) * 1e-9 <= cfg.alone_return_s
        if soon and self._restarted(stamp_ns, cands, by_id):
            return
        d = np.array([np.linalg.norm(t.position_m[:2] - centre) for _, t in cands])
        other = np.array([r.track_id in self.others for r, _ in cands])
        whole_scene = radius >= cfg.max_gate_m
        if self.reid is not None and self.reid.ready:
            # inside the gate: now, or at birth about the loss (the track has followed that person since)
            born = [cfg.births_in_gate and self._born_about_loss(r.track_id, theirs_too=True) for r, _ in cands]
            inside = (d <= radius) | np.array(born, dtype=bool)
            scores = self._scores(cands)
            self.verdicts = [(r.track_id, float(s)) for (r, _), s in zip(cands, scores, strict=True)]
            # someone seen beside the target is taken only on a clear verdict (the tracker may have swapped ids)
            ok = (scores > cfg.reid_threshold) & (~other | (scores > cfg.reid_threshold + cfg.reid_other_margin))
            if not whole_scene:
                ok &= inside
            if ok.any():
                i = (
                    int(np.argmax(np.where(ok, scores, -np.inf)))
                    if whole_scene
                    else int(np.argmin(np.where(ok, d, np.inf)))
                )
                self._recapture(stamp_ns, cands[i], by_id)
                return
            # a newcomer whose verdicts over the last `relaxed_after_s` fall short of the threshold, on average,
            # but not by much, and stand out from every other candidate's (the target seen from a side it never
            # showed: front, not back; one frame's verdict is noisy, their mean less so)
            means, long = self._mean_verdicts(stamp_ns, cands, scores)
            fresh = ~other & long & (means > cfg.reid_threshold - cfg.reid_relax)
            if not whole_scene:
                fresh &= inside
            if not fresh.any():
                return
            i = int(np.argmax(np.where(fresh, means, -np.inf)))
            rest = np.delete(means, i)
            if len(rest) == 0 or means[i] - rest.max() >= cfg.reid_relax:
                self._recapture(stamp_ns, cands[i], by_id)
        else:  # no model (yet): by position, within the gate (the whole scene needs the re-identifier)
            inside = (d <= radius) & ~other
            if mine is not None and self.track_id not in self.others:
                # by position alone, someone who was beside the target is taken only once the own track, which
                # may yet come back, is gone (they may have swapped, or the two merged into one cluster)
                inside &= np.array([r.track_id not in self._suspects for r, _ in cands])
            if inside.any():
                self._recapture(stamp_ns, cands[int(np.argmin(np.where(inside, d, np.inf)))], by_id)

    def _judge_return(self, mine, by_id: dict, centre: np.ndarray, radius: float) -> tuple:
        """The own track came back beside someone who passed close by while the target was lost: the
        re-identifier's verdict on it, and (with `reid_swap_margin`) of the other tracks inside the gate the one it
        scores highest, with its score, when that clears the threshold and beats the own track's verdict by the
        margin (the two tracks may have swapped where their clusters merged: the own track is not taken back while
        it stands). Returns (own score, rival or None, rival's score or nan)."""
        cfg = self.cfg
        rivals = []
        if cfg.reid_swap_margin > 0:
            rivals = [
                (r, t)
                for r, t in by_id.values()
                if r.track_id != self.track_id
                and r.state == TrackState.CONFIRMED
                and r.detection is not None
                and np.linalg.norm(t.position_m[:2] - centre) <= radius
            ]
        scores = self._scores([mine, *rivals])
        self.verdicts = [(r.track_id, float(s)) for (r, _), s in zip([mine, *rivals], scores, strict=True)]
        own = float(scores[0])
        if rivals:
            i = int(np.argmax(scores[1:]))
            best = float(scores[1 + i])
            if best > cfg.reid_threshold and best - own >= cfg.reid_swap_margin:
                return own, rivals[i], best
        return own, None, float("nan")

    def _after_encounter(self, stamp_ns: int, mine, by_id: dict) -> bool:
        """Someone who came within `encounter_m` of the target (their clusters may have merged, and the tracks
        swapped when they parted) is weighed against the target's track once the two stand apart again: over
        `encounter_frames` frames of theirs, the re-identifier's mean verdict on each (on the target's track while
        it is seen). When theirs clears the threshold and beats the target's track's by `encounter_margin` (or the
        target's track went unseen), the target moves to their track (a swap undone).
        Returns whether it moved."""
        cfg = self.cfg
        here = mine[1].position_m[:2]
        for r, t in by_id.values():
            if r.track_id != self.track_id and r.state != TrackState.TENTATIVE:
                if np.linalg.norm(t.position_m[:2] - here) < cfg.encounter_m:
                    self._encounters[r.track_id] = [stamp_ns, [], []]  # (again) near: judged once apart
        if not self._encounters or not self.reid.ready:
            return False
        for tid, entry in list(self._encounters.items()):
            other = by_id.get(tid)
            if other is None or tid == self.track_id or (stamp_ns - entry[0]) * 1e-9 > cfg.encounter_window_s:
                del self._encounters[tid]
                continue
            r, t = other
            apart = np.linalg.norm(t.position_m[:2] - here) >= cfg.encounter_apart_m
            if not apart or r.state != TrackState.CONFIRMED or r.detection is None:
                continue
            seen = [r.detection] if mine[0].detection is None else [r.detection, mine[0].detection]
            scores = self.reid.scores(seen)
            entry[2].append(float(scores[0]))
            self.verdicts.append((tid, float(scores[0])))
            if len(scores) > 1:  # the target's track may coast, unseen: nothing to score
                entry[1].append(float(scores[1]))
                self.verdicts.append((self.track_id, float(scores[1])))
            if len(entry[2]) < cfg.encounter_frames:
                continue
            del self._encounters[tid]
            m_theirs = float(np.mean(entry[2]))
            m_own = float(np.mean(entry[1])) if entry[1] else -np.inf
            if m_theirs > cfg.reid_threshold and m_theirs - m_own >= cfg.encounter_margin:
                self.others.add(self.track_id)
                self.others.discard(tid)
                self.corrections += 1
                self._recapture(stamp_ns, other, by_id)
                self._encounters = {}
                return True
        return False

    def _after_merge(self, stamp_ns: int, mine, by_id: dict) -> bool:
        """Another person's track (confirmed, or coasting) that took no detection within `merge_m` of the target's,
        which took one (or took one within `merge_seen_m`): their clusters merged, or stand side by side, and the
        tracks may part the wrong way. Both people's motion before
        the merge is carried on (the target's smoother and the other track's velocity, predicting only); once that
        track, or a track born since, stands `merge_apart_m` from the target's, the two are matched to the two
        predictions, and when the target's track fits the other person's and the other track the target's, by
        `merge_margin_m` in the summed distances, the target moves to the other track. Returns whether it moved."""
        cfg, here = self.cfg, mine[1].position_m[:2]
        m = self._merge
        if m is None:
            if mine[0].detection is None:
                return False
            for r, t in by_id.values():
                if (
                    r.track_id != self.track_id
                    and r.track_id in self.others
                    and r.state in (TrackState.CONFIRMED, TrackState.LOST)
                    and np.linalg.norm(t.position_m[:2] - here)
                    < (cfg.merge_m if r.detection is None else cfg.merge_seen_m)
                ):
                    self._merge = {
                        "since": stamp_ns,
                        "last": stamp_ns,
                        "other": r.track_id,
                        "newest": max(by_id),
                        "motion": copy.deepcopy(self.smoother),
                        "theirs": (t.position_m[:2].copy(), np.asarray(t.velocity_mps, dtype=float).copy()),
                    }
                    self.merges += 1
                    break
            return False
        elapsed = (stamp_ns - m["since"]) * 1e-9
        if elapsed > cfg.merge_window_s:
            self._merge = None
            return False
        m["motion"].predict((stamp_ns - m["last"]) * 1e-9)
        m["last"] = stamp_ns
        ours_at = m["motion"].position
        theirs_at = m["theirs"][0] + m["theirs"][1] * elapsed
        cands = [
            (float(np.linalg.norm(t.position_m[:2] - ours_at) - np.linalg.norm(t.position_m[:2] - theirs_at)), r, t)
            for r, t in by_id.values()
            if (r.track_id == m["other"] or r.track_id > m["newest"])
            and r.track_id != self.track_id
            and r.state == TrackState.CONFIRMED
            and r.detection is not None
            and np.linalg.norm(t.position_m[:2] - here) >= cfg.merge_apart_m
            and min(np.linalg.norm(t.position_m[:2] - ours_at), np.linalg.norm(t.position_m[:2] - theirs_at)) <= NEAR_M
        ]
        if not cands:
            return False
        fit, r, t = min(cands, key=lambda c: c[0])  # the candidate that fits the target's motion best
        # summed distances: kept (own -> ours, theirs -> theirs) against swapped (own -> theirs, theirs -> ours)
        gain = float(np.linalg.norm(here - ours_at) - np.linalg.norm(here - theirs_at)) - fit
        if gain > cfg.merge_margin_m:
            self.others.add(self.track_id)
            self.others.discard(r.track_id)
            self.splits += 1
            self._recapture(stamp_ns, (r, t), by_id)
            return True
        if gain < -cfg.merge_margin_m:
            self._merge = None  # the tracks parted the right way
        return False

    def _restarted(self, stamp_ns: int, cands: list, by_id: dict) -> bool:
        """Soon after the target was lost, a track born about then inside the gate, with nobody else near the target
        since (but people who stood apart from it when it was lost and have been seen every frame since, each on
        their own track), is the target's track started anew (a person who turned on the spot outran the filter's
        prediction, and a new track took them up): like the own track back alone, it is taken back without the
        re-identifier (which has seen the person from one side only), even when it was counted among the others
        (it stood too far from the target's lagging track). Returns whether it was."""
        for rt in cands:
            r, t = rt
            if (
                r.track_id == self.track_id
                or not self._born_about_loss(r.track_id, theirs_too=False)
                or not self._near - self._steady <= {r.track_id}
            ):
                continue
            self._recapture(stamp_ns, rt, by_id)
            return True
        return False

    def _note_births(self, stamp_ns: int, by_id: dict) -> None:
        """Remember the tracks born this frame inside the target's gate, for a while: for `_restarted` not one born
        where someone else's track was last seen lately (that person, back on a new track, may be it); for the
        re-identifier's gate (`births_in_gate`) every one (it tells the two apart)."""
        keep = int((self.cfg.alone_return_s + RESTART_BEFORE_S) * 1e9)
        self._born = {k: v for k, v in self._born.items() if stamp_ns - v[0] <= keep and k in by_id}
        self._seen = {k: v for k, v in self._seen.items() if stamp_ns - v[0] <= keep}
        radius, centre = self._gate_radius(stamp_ns), self.smoother.position
        for r, t in by_id.values():
            if r.born_ns == stamp_ns and np.linalg.norm(t.position_m[:2] - centre) <= radius:
                self._born[r.track_id] = (stamp_ns, self._theirs(t.position_m[:2], centre, by_id))
        for r, t in by_id.values():
            if r.detection is not None:
                self._seen[r.track_id] = (stamp_ns, t.position_m[:2].copy())

    def _born_about_loss(self, track_id: int, theirs_too: bool) -> bool:
        """Whether the track was born inside the gate `RESTART_BEFORE_S` before the loss or since (with
        `theirs_too`, also where someone else's track was last seen)."""
        stamp, theirs = self._born.get(track_id, (None, True))
        return (
            stamp is not None
            and stamp >= self.lost_since_ns - int(RESTART_BEFORE_S * 1e9)
            and (theirs_too or not theirs)
        )

    def _theirs(self, xy: np.ndarray, centre: np.ndarray, by_id: dict) -> bool:
        """Whether someone else's track (one of the others) was last seen lately nearer to `xy` than the gate's
        centre is, and within `confident_separation_m`, and is lost or gone now: a track at `xy` may be that
        person back."""
        d = min(float(np.linalg.norm(xy - centre)), self.cfg.confident_separation_m)
        return any(
            k in self.others and (k not in by_id or by_id[k][0].state == TrackState.LOST) and np.linalg.norm(p - xy) < d
            for k, (_, p) in self._seen.items()
        )

    def _people_near(self, by_id: dict, mine, centre: np.ndarray) -> set[int]:
        """The tracks other than the own one (in any state) near the own track or the gate's centre."""
        sep = self.cfg.confident_separation_m
        spots = [centre] if mine is None else [centre, mine[1].position_m[:2]]
        return {
            r.track_id
            for r, t in by_id.values()
            if r.track_id != self.track_id and any(np.linalg.norm(t.position_m[:2] - spot) < sep for spot in spots)
        }

    def _mean_verdicts(self, stamp_ns: int, cands: list, scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each candidate's mean verdict over the last `relaxed_after_s`, and whether it has been scored, without a
        gap that long, for at least that long."""
        window = int(self.cfg.relaxed_after_s * 1e9)
        means, long = np.empty(len(cands)), np.zeros(len(cands), dtype=bool)
        for k, ((r, _), score) in enumerate(zip(cands, scores, strict=True)):
            entry = self._scored.setdefault(r.track_id, [stamp_ns, []])
            if entry[1] and stamp_ns - entry[1][-1][0] > window:  # a gap: a fresh start
                entry[:] = [stamp_ns, []]
            since, seen = entry
            seen.append((stamp_ns, float(score)))
            while seen[0][0] < stamp_ns - window:
                seen.pop(0)
            means[k] = np.mean([v for _, v in seen])
            long[k] = stamp_ns - since >= window
        return means, long

    def _recapture(self, stamp_ns: int, rt, by_id: dict) -> None:
        r, t = rt
        self.track_id = r.track_id
        self.status = TargetStatus.REACQUIRED
        self.reacquired_ns = stamp_ns
        self.lost_since_ns = None
        self._scored = {}
        self._refused = 0
        self._near = set()
        self._encounters.pop(r.track_id, None)  # the others met lately are still weighed against it
        self._merge = None
        self.recaptures += 1
        self.smoother.reset(t.position_m[:2])
        self._update(stamp_ns, rt, by_id, smooth=False)

    def _update(self, stamp_ns: int, rt, by_id: dict, smooth: bool = True) -> None:
        r, t = rt
        if smooth:
            self.smoother.update(t.position_m[:2])
        self.z_m = t.position_m[2]
        # bookkeeping of who is not the target, and the re-identifier's samples while tracking is confident
        others = [(o, ot) for o, ot in by_id.values() if o.track_id != r.track_id and o.state == TrackState.CONFIRMED]
        for o, ot in others:  # one right on the target may be the target's own twin (its cluster split)
            if np.linalg.norm(ot.position_m[:2] - t.position_m[:2]) >= self.cfg.other_min_m:
                self.others.add(o.track_id)
        if self.reid is None or self.status != TargetStatus.TRACKING or r.detection is None or r.weak:
            return
        near = [np.linalg.norm(ot.position_m[:2] - t.position_m[:2]) for _, ot in others]
        if near and min(near) < self.cfg.confident_separation_m:
            return  # someone close by: the clusters might be mixed up
        self.reid.observe(
            stamp_ns,
            r.detection,
            [(o.track_id, o.detection) for o, _ in others if o.detection is not None],
            self._view(t),
        )

    def _view(self, t: Track) -> int:
        return view_of(t.position_m, t.velocity_mps, self._sensor_xy, self.reid.cfg.standing_mps)

    def _scores(self, pairs: list) -> np.ndarray:
        """The re-identifier's verdicts on (record, track) pairs, each scored for the way it walks."""
        return self.reid.scores([r.detection for r, _ in pairs], [self._view(t) for _, t in pairs])

    def _state(self, T_ws: np.ndarray) -> TargetState:
        if self.status == TargetStatus.NONE:
            return TargetState()
        pw = np.array([*self.smoother.position, self.z_m])
        ps = (np.linalg.inv(T_ws) @ np.r_[pw, 1.0])[:3]
        vs = (T_ws[:3, :3].T @ np.r_[self.smoother.velocity, 0.0])[:2]
        return TargetState(self.status, self.target_id, ps, pw, vs)
