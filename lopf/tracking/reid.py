"""The online re-identifier (paper §III-B): an RBF-SVM that tells the target from everything else, trained on
samples labelled automatically while tracking is confident — the target's clusters positive, other people's
negative — and on object and passer-by negatives shipped with lopf (collected in the simulator by
`python -m training.reid_negatives`), so that it works before any other person has been seen. The set is
bounded (the latest samples of each kind). It is retrained on a timer (paper: 30 s), when the scene changes (a
person not seen before) and when the target is lost with samples the model has not seen (`refresh`: a model
from the first seconds knows the target only close up, as it was then), in a background thread, off the frame
loop; it is dormant while the target is tracked and consulted only when the target is lost.

Features: the classifier's shape features f3-f5 and cues that tell people apart — the height of the top above
the ground, the box's height, width and depth, and the intensities of the clothes on legs and torso (a
histogram of the whole cluster changes between front and back; the clothes do not). f1 and f2 (the number of
points and the nearest range) say how far a person is, not who: they are left out. Every feature is
standardised; the cues are weighted so that, together, they count `cue_weight` times as much as the 399 shape
values in the RBF kernel.

Views (`across_views`): a person followed from behind shows the back; coming back, the front. Some cues change
between the two: what is carried on the back (the torso's intensity, the body's depth), and the top (the field of
view cuts the head of a person near by, and a person followed is near by). Each target sample keeps the way the
target was walking, seen from the sensor (away, toward, across, or standing: facing unknown), and each training
also fits a second model without those cues; a candidate walking a way the target was not seen walking (in
`view_min_samples` samples) gets the higher of the two models' verdicts (with nothing on the back, the cues of the
front may match too, and then the full model knows more).

A model trained at sensor time t is put to use at the first frame at or after t + `activation_s`: the result
of a run does not depend on how fast the machine trains (offline runs wait for it there, live ones never have
to).
"""

from __future__ import annotations

import logging
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from importlib import resources
from pathlib import Path

import numpy as np

from lopf.types import Detection

log = logging.getLogger(__name__)

N_SHAPE = 399  # f3 (98), f4 (45), f5 (256)


N_CUES = 6
VIEWS = ("standing", "away", "toward", "across")  # how a person walks, seen from the sensor
VIEW_CUES = (0, 1, 3, 5)  # cues that change between front and back: top, box height, depth, torso intensity
_ACROSS_DROP = np.array([N_SHAPE + c for c in VIEW_CUES])
_BAND_MIDS = np.array([2.5, 7.5, 15, 27.5, 42.5, 62.5, 87.5, 150.0])  # a typical intensity of each band


def without_view_cues(X: np.ndarray) -> np.ndarray:
    """Feature rows less the cues that change between front and back (the second model's features)."""
    return np.delete(X, _ACROSS_DROP, axis=1)


def cue_vector(d: Detection) -> np.ndarray:
    """(6,) top height, box height, width, depth, mean intensity of the legs and of the torso (clothes; where a
    band is unseen, the other's value or the cluster's overall level)."""
    l, w, h = (float(v) for v in d.size_m)
    top = d.top_m if np.isfinite(d.top_m) else h
    legs, torso = (np.nan, np.nan) if d.intensity_profile is None else (float(v) for v in d.intensity_profile)
    if np.isnan(legs) and np.isnan(torso):
        hist = d.intensity_hist if d.intensity_hist is not None else np.full(8, 1 / 8)
        legs = torso = float(hist @ _BAND_MIDS)
    elif np.isnan(legs):
        legs = torso
    elif np.isnan(torso):
        torso = legs
    return np.array([top, h, max(l, w), min(l, w), legs, torso])


def reid_vector(d: Detection) -> np.ndarray:
    """The re-identifier's raw features of a detection: f3-f5 then the cues."""
    shape = d.features[2:] if d.features is not None else np.zeros(N_SHAPE)
    return np.concatenate([shape.astype(np.float64), cue_vector(d)])


def view_of(xy: np.ndarray, velocity: np.ndarray, sensor_xy: np.ndarray, standing_mps: float) -> int:
    """Index into VIEWS of a person at `xy` walking at `velocity`, seen from `sensor_xy` (all on the ground)."""
    speed = float(np.hypot(velocity[0], velocity[1]))
    ray = np.asarray(xy[:2], dtype=float) - np.asarray(sensor_xy[:2], dtype=float)
    reach = float(np.hypot(ray[0], ray[1]))
    if speed < standing_mps or reach < 1e-6:
        return 0
    cos = float(velocity[0] * ray[0] + velocity[1] * ray[1]) / (speed * reach)
    return 1 if cos > 0.5 else 2 if cos < -0.5 else 3


def shipped_negatives() -> Path:
    return Path(str(resources.files("lopf") / "data" / "reid_negatives.npz"))


class ReidModel:
    """A fitted SVM with its standardisation."""

    def __init__(self, svm, mean: np.ndarray, scale: np.ndarray, n_pos: int, n_neg: int):
        self.svm, self.mean, self.scale, self.n_pos, self.n_neg = svm, mean, scale, n_pos, n_neg
        self.across: ReidModel | None = None  # the model without the view-dependent cues
        self.views: frozenset[int] = frozenset()  # the views the target was seen in (enough samples of each)

    def decision(self, X: np.ndarray, views: np.ndarray | None = None) -> np.ndarray:
        """Decision values of raw feature rows; with `views` (one per row), rows of a view the target was not
        seen in get the higher of this model's verdict and that of the model without the view-dependent cues."""
        out = self.svm.decision_function((X - self.mean) / self.scale)
        if views is not None and self.across is not None:
            unseen = ~np.isin(views, list(self.views))
            if unseen.any():
                out[unseen] = np.maximum(out[unseen], self.across.decision(without_view_cues(X[unseen])))
        return out


def fit_model(pos: np.ndarray, neg: np.ndarray, weights: np.ndarray, C: float, cue_weight: float = 8.0) -> ReidModel:
    from sklearn.svm import SVC

    X = np.vstack([pos, neg])
    y = np.r_[np.ones(len(pos)), np.zeros(len(neg))]
    mean = X.mean(axis=0)
    scale = X.std(axis=0) + 1e-6
    n_cue = X.shape[1] - N_SHAPE
    scale[N_SHAPE:] /= np.sqrt(cue_weight * N_SHAPE / max(n_cue, 1))  # the cues' weight against the shape values
    sw = np.r_[np.full(len(pos), len(neg) / max(len(pos), 1)), weights]
    svm = SVC(kernel="rbf", C=C, gamma="scale")
    svm.fit((X - mean) / scale, y, sample_weight=sw)
    return ReidModel(svm, mean, scale, len(pos), len(neg))


def _warm_up() -> None:
    from sklearn.svm import SVC

    SVC(kernel="rbf").fit(np.array([[0.0], [1.0], [0.1], [0.9]]), [0, 1, 0, 1])


class Reidentifier:
    def __init__(self, cfg, negatives_path: Path | None = None):
        self.cfg = cfg
        self.pos: deque = deque(maxlen=cfg.max_samples)
        self.pos_view: deque = deque(maxlen=cfg.max_samples)  # the view (VIEWS) of each target sample
        self.neg: deque = deque(maxlen=cfg.max_samples)  # (features, person id)
        self.fixed = self._load_negatives(negatives_path)
        self.model: ReidModel | None = None
        self._pending: tuple[Future, int] | None = None  # (training, activation stamp)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="lopf-reid") if cfg.background else None
        # the first fit in a process pays for importing scikit-learn (0.5-2 s): pay it now, not in a retraining
        if self._pool is not None:
            self._pool.submit(_warm_up)
        else:
            _warm_up()
        self._last_train_ns: int | None = None
        self._last_sample_ns: int | None = None
        self._seen_people: set[int] = set()
        self._trained_people: set[int] = set()
        self._n_pos = self._trained_pos = 0  # target samples taken in all, and when the model was last trained
        self._refresh = False
        self.trainings = 0
        self.train_ms: list[float] = []

    def _load_negatives(self, path: Path | None) -> np.ndarray:
        path = path or shipped_negatives()
        if not path.is_file():
            log.warning(
                "%s: no shipped re-identification negatives; the re-identifier starts from seen people only", path
            )
            return np.zeros((0, N_SHAPE + N_CUES))
        with np.load(path) as z:
            return np.asarray(z["features"], dtype=np.float64)

    def observe(self, stamp_ns: int, target: Detection, others: list[tuple[int, Detection]], view: int = 0) -> None:
        """Samples from a confident frame: the target's detection (seen in `view`, an index into VIEWS) and those
        of other people (track ids)."""
        if self._last_sample_ns is not None and (stamp_ns - self._last_sample_ns) * 1e-9 < self.cfg.sample_every_s:
            return
        self._last_sample_ns = stamp_ns
        self.pos.append(reid_vector(target))
        self.pos_view.append(int(view))
        self._n_pos += 1
        for pid, d in others:
            self.neg.append((reid_vector(d), pid))
            self._seen_people.add(pid)

    def refresh(self) -> None:
        """The target was lost: retrain at the next tick if there are target samples the model has not seen
        (at most every `min_interval_s`, like a change of scene)."""
        self._refresh = True

    def tick(self, stamp_ns: int) -> None:
        """Start a retraining when due; put a finished one to use when its activation time has come."""
        if self._pending is not None:
            future, active_at = self._pending
            if stamp_ns >= active_at or (self._pool is None):
                try:
                    self.model = future.result()  # waits only if this machine trained slower than activation_s
                    self.trainings += 1
                except Exception as err:  # a failed fit keeps the previous model
                    log.warning("re-identifier training failed: %s", err)
                self._pending = None
        if self._pending is not None or len(self.pos) < self.cfg.min_positive:
            return
        due = self._last_train_ns is None or (stamp_ns - self._last_train_ns) * 1e-9 >= self.cfg.retrain_s
        changed = bool(self._seen_people - self._trained_people) or (self._refresh and self._n_pos > self._trained_pos)
        if not (due or (changed and (stamp_ns - (self._last_train_ns or 0)) * 1e-9 >= self.cfg.min_interval_s)):
            return
        self._last_train_ns = stamp_ns
        self._trained_people = set(self._seen_people)
        self._trained_pos, self._refresh = self._n_pos, False
        pos = np.array(self.pos)
        seen = np.array([f for f, _ in self.neg]) if self.neg else np.zeros((0, pos.shape[1]))
        neg = np.vstack([seen, self.fixed]) if len(self.fixed) else seen
        weights = np.r_[np.full(len(seen), 1.0), np.full(len(self.fixed), self.cfg.shipped_weight)]
        views = np.array(self.pos_view) if self.cfg.across_views else None
        job = (pos, neg, weights, self.cfg.C, self.cfg.cue_weight, views)
        if self._pool is None:
            self._pending = (_done(self._fit(*job)), stamp_ns)
        else:
            self._pending = (self._pool.submit(self._fit, *job), stamp_ns + int(self.cfg.activation_s * 1e9))
        if self._pool is None:
            self.tick(stamp_ns)

    def _fit(self, pos, neg, weights, C, cue_weight, views) -> ReidModel:
        import time

        t0 = time.perf_counter()
        model = fit_model(pos, neg, weights, C, cue_weight)
        if views is not None:
            kinds, counts = np.unique(views, return_counts=True)
            enough = counts >= self.cfg.view_min_samples
            model.views = frozenset(int(k) for k in kinds[enough])
            model.across = fit_model(without_view_cues(pos), without_view_cues(neg), weights, C, cue_weight)
        self.train_ms.append((time.perf_counter() - t0) * 1e3)
        return model

    @property
    def ready(self) -> bool:
        return self.model is not None

    def scores(self, detections: list[Detection], views: list[int] | None = None) -> np.ndarray:
        """Decision values (> threshold: the target) of candidate detections, seen in `views` (VIEWS; None: as
        the target was); nan without a model."""
        if self.model is None or not detections:
            return np.full(len(detections), np.nan)
        X = np.array([reid_vector(d) for d in detections])
        return self.model.decision(X, None if views is None else np.asarray(views))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


def _done(value) -> Future:
    f: Future = Future()
    f.set_result(value)
    return f
