"""Tracking and target metrics against labels with person ids (the simulator's, or any lopf labels.jsonl).

- tt: frames in which the target is in view (at least `min_points` points) and lopf tracks it correctly (state
  tracking or reacquired, its position within `match_m` of the labelled target) / frames with the target in
  view (the paper's TT).
- ids: changes of the target's id (the paper's IDS); swaps: times the target lopf follows moved from one
  labelled person to another (while two people are both within `match_m` of it, it stays on the one it was on).
- recaptures: lost -> reacquired events, correct when the person taken back is the labelled target; returns:
  times the target came back into view after `return_gap_s` or more out of it, and of those, how many lopf was
  tracking again within `return_window_s`.
- target position error (RMS, m) in the sensor frame, and in the world frame when the labels carry sensor
  poses (lopf's world is aligned to the labels' at the first frame).
- MOTA, MOTP (m), IDF1 over all visible people, from py-motmetrics; lopf's hypotheses are its confirmed tracks.
"""

from __future__ import annotations

import numpy as np

from lopf.io.labels import LabelFrame
from lopf.types import FrameResult, TargetStatus, TrackState


class TrackingMetrics:
    def __init__(
        self, match_m: float = 0.5, min_points: int = 10, return_gap_s: float = 2.0, return_window_s: float = 3.0
    ):
        import motmetrics as mm

        self.mm = mm
        self.acc = mm.MOTAccumulator(auto_id=False)
        self.match_m, self.min_points = match_m, min_points
        self.return_gap_s, self.return_window_s = return_gap_s, return_window_s
        self.frames = self.in_view = self.tracked = 0
        self.ids = self.swaps = 0
        self.recaptures = self.recaptures_correct = self.recaptures_wrong = 0
        self.returns = self.returns_recaptured = 0
        self.err_sensor: list[float] = []
        self.err_world: list[float] = []
        self.wrong_frames = 0  # lopf tracking something that is not the target
        self._last_id = None
        self._last_person = None
        self._last_status = TargetStatus.NONE
        self._align: np.ndarray | None = None
        self._out_since_s: float | None = None
        self._pending_return: float | None = None  # time the target came back, until lopf tracks it

    def add(self, r: FrameResult, truth: LabelFrame | None, stamp_s: float | None = None) -> None:
        if truth is None:
            return
        t_s = r.stamp_ns * 1e-9 if stamp_s is None else stamp_s
        self.frames += 1
        people = [b for b in truth.objects if b.is_person]
        visible = [b for b in people if b.num_points is None or b.num_points >= self.min_points]
        target = next((b for b in people if b.target), None)
        target_visible = target is not None and any(b is target for b in visible)
        T_ours = r.T_world_sensor
        inv = np.linalg.inv(T_ours)
        # the target
        tg = r.target
        active = tg.status in (TargetStatus.TRACKING, TargetStatus.REACQUIRED) and tg.position_sensor_m is not None
        matched = None  # the labelled person lopf's target is on
        if active:
            d = [np.linalg.norm(tg.position_sensor_m[:2] - b.center_m[:2]) for b in people]
            last = next((k for k, b in enumerate(people) if b.id == self._last_person), None)
            if last is not None and d[last] <= self.match_m:
                matched = people[last]  # two people closer than match_m: the one followed so far keeps it
            elif d and min(d) <= self.match_m:
                matched = people[int(np.argmin(d))]
        if target_visible:
            self.in_view += 1
            if active and matched is target:
                self.tracked += 1
                self.err_sensor.append(float(np.linalg.norm(tg.position_sensor_m[:2] - target.center_m[:2])))
                if truth.sensor_pose is not None:
                    if self._align is None:
                        self._align = truth.sensor_pose @ inv
                    pw = self._align @ np.r_[tg.position_world_m, 1.0]
                    tw = truth.sensor_pose @ np.r_[target.center_m, 1.0]
                    self.err_world.append(float(np.linalg.norm(pw[:2] - tw[:2])))
        if truth.sensor_pose is not None and self._align is None:
            self._align = truth.sensor_pose @ inv
        if active and matched is not target:
            self.wrong_frames += 1
        if tg.target_id is not None:
            if self._last_id is not None and tg.target_id != self._last_id:
                self.ids += 1
            self._last_id = tg.target_id
        if matched is not None:
            if self._last_person is not None and matched.id != self._last_person:
                self.swaps += 1
            self._last_person = matched.id
        if tg.status == TargetStatus.REACQUIRED and self._last_status == TargetStatus.LOST:
            self.recaptures += 1
            if matched is target and target is not None:
                self.recaptures_correct += 1
            else:
                self.recaptures_wrong += 1
        self._last_status = tg.status
        # returns of the target into view
        if not target_visible:
            self._out_since_s = t_s if self._out_since_s is None else self._out_since_s
        else:
            if self._out_since_s is not None and t_s - self._out_since_s >= self.return_gap_s:
                self.returns += 1
                self._pending_return = t_s
            self._out_since_s = None
        if self._pending_return is not None:
            if active and matched is target:
                self.returns_recaptured += 1
                self._pending_return = None
            elif t_s - self._pending_return > self.return_window_s:
                self._pending_return = None
        # all people: CLEAR-MOT and IDF1
        gt_ids = [b.id for b in visible]
        hyp = [t for t in r.tracks if t.state == TrackState.CONFIRMED]
        if hyp and truth.view is not None:  # tracks where the labels do not hold are neither right nor wrong
            at = np.array([(inv @ np.r_[t.position_m, 1.0])[:3] for t in hyp])
            hyp = [t for t, ok in zip(hyp, truth.in_view(at), strict=True) if ok]
        hyp_ids = [t.track_id for t in hyp]
        if gt_ids and hyp:
            g = np.array([b.center_m[:2] for b in visible])
            h = np.array([(inv @ np.r_[t.position_m, 1.0])[:2] for t in hyp])
            dist = np.linalg.norm(g[:, None] - h[None], axis=2)
            dist[dist > self.match_m] = np.nan
        else:
            dist = np.zeros((len(gt_ids), len(hyp_ids)))
        self.acc.update(gt_ids, hyp_ids, dist, frameid=self.frames)

    def summary(self) -> dict:
        mm = self.mm
        out = {
            "frames": self.frames,
            "target_in_view_frames": self.in_view,
            "tt": self.tracked / self.in_view if self.in_view else None,
            "ids": self.ids,
            "swaps": self.swaps,
            "wrong_target_frames": self.wrong_frames,
            "recaptures": self.recaptures,
            "recaptures_correct": self.recaptures_correct,
            "recaptures_wrong": self.recaptures_wrong,
            "returns": self.returns,
            "returns_recaptured": self.returns_recaptured,
            "target_error_rms_m": _rms(self.err_sensor),
            "target_error_world_rms_m": _rms(self.err_world),
        }
        if self.frames:
            s = mm.metrics.create().compute(self.acc, metrics=["mota", "motp", "idf1", "num_switches"], name="all")
            out.update(
                MOTA=_num(s["mota"].iloc[0]),
                MOTP_m=_num(s["motp"].iloc[0]),
                IDF1=_num(s["idf1"].iloc[0]),
                id_switches=int(s["num_switches"].iloc[0]),
            )
        return out


def _rms(v: list[float]) -> float | None:
    return float(np.sqrt(np.mean(np.square(v)))) if v else None


def _num(v) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None
