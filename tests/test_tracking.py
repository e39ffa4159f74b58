"""Tracking: the batched UKF against filterpy's, global-nearest-neighbour association, the track lifecycle,
the particle filter, the target's selection and recapture, the re-identifier, odometry and the metrics."""

import json

import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
from test_cli import read_csv

from conftest import ROOT, run_lopf
from lopf.config import LopfConfig, load_config
from lopf.detection.detector import Detector
from lopf.errors import ConfigError
from lopf.eval.tracking import TrackingMetrics
from lopf.io.labels import LabelBox, LabelFrame, label_frame
from lopf.odometry import Odometry, _angle, level_sweep, read_poses
from lopf.pipeline import Follower, body_centres, person_points
from lopf.sim.simulator import Simulation
from lopf.sim.suite import make_scenario
from lopf.tracking.association import assign, mahalanobis2
from lopf.tracking.pf import ParticleBank, hellinger
from lopf.tracking.reid import N_CUES, N_SHAPE, Reidentifier, fit_model
from lopf.tracking.tracker import Observation, Tracker, TrackRecord
from lopf.tracking.ukf import BatchUKF, ConstantVelocity, CoordinatedTurn
from lopf.types import Detection, Frame, FrameResult, TargetState, TargetStatus, Track, TrackState


@pytest.mark.parametrize("model", [ConstantVelocity(1.2), CoordinatedTurn(1.0, 0.8)], ids=["cv", "ct"])
def test_batch_ukf_equals_filterpy(model):
    """The batched UKF is filterpy's UnscentedKalmanFilter with Merwe sigma points, to rounding."""
    rng = np.random.default_rng(0)
    b = BatchUKF(model, 0.1)
    kw = {}
    if model.angle is not None:

        def x_mean(s, w):
            m = w @ s
            m[3] = np.arctan2(w @ np.sin(s[:, 3]), w @ np.cos(s[:, 3]))
            return m

        def residual_x(a, c):
            d = a - c
            d[3] = (d[3] + np.pi) % (2 * np.pi) - np.pi
            return d

        kw = dict(x_mean_fn=x_mean, residual_x=residual_x)
    ref = UnscentedKalmanFilter(
        model.n,
        2,
        0.1,
        lambda x: x[:2],
        lambda x, dt: model.f(x[None], dt)[0],
        MerweScaledSigmaPoints(model.n, alpha=1.0, beta=2.0, kappa=0.0),
        **kw,
    )
    x0, P0 = model.initial(np.array([1.0, 2.0]), 0.04)
    if model.n == 5:
        x0[2], x0[3] = 1.0, 0.3
    ref.x, ref.P, ref.R = x0.copy(), P0.copy(), b.R.copy()
    x, P = x0[None].copy(), P0[None].copy()
    for k in range(50):
        dt = 0.1 if k % 7 else 0.25
        ref.Q = model.Q(dt)
        ref.predict(dt=dt)
        xm, Pm, sf = b.predict(x, P, dt)
        z = np.array([1 + 0.1 * k, 2 + 0.05 * k]) + rng.normal(0, 0.05, 2)
        ref.update(z)
        x, P = b.update(xm, Pm, sf, z[None])
    np.testing.assert_allclose(x[0], ref.x, atol=1e-9)
    np.testing.assert_allclose(P[0], ref.P, atol=1e-9)


def test_assignment_is_optimal_not_greedy():
    # greedy would give row 0 its cheapest column 0 (cost 1), leaving row 1 with 10: total 11; optimal is 2 + 2
    cost = np.array([[1.0, 2.0], [2.0, 10.0]])
    assert sorted(assign(cost, np.ones_like(cost, bool))) == [(0, 1), (1, 0)]
    # a forbidden pair is never returned, even where it is the only one left
    allowed = np.array([[True, False], [True, False]])
    assert assign(cost, allowed) == [(1, 0)] or assign(cost, allowed) == [(0, 0)]
    assert len(assign(cost, allowed)) == 1
    # a far detection (cost 8) that a fragment (cost 2) would leave to the first track: with a cost for a miss
    # (4.6 each), the near track takes it and the far one nothing
    cost = np.array([[8.0, 50.0], [0.5, 2.0]])
    allowed = np.array([[True, False], [True, True]])
    assert sorted(assign(cost, allowed)) == [(0, 0), (1, 1)]
    assert assign(cost, allowed, miss=4.6) == [(1, 0)]
    # a lone pair is made only where it beats two misses
    assert assign(np.array([[3.0]]), np.array([[True]]), miss=1.0) == []
    assert assign(np.array([[1.5]]), np.array([[True]]), miss=1.0) == [(0, 0)]
    d2 = mahalanobis2(np.array([[1.0, 0.0]]), np.zeros((1, 2)), np.eye(2)[None] * 0.25)
    assert d2.shape == (1, 1) and d2[0, 0] == pytest.approx(4.0)


def det(x: float, y: float, z: float = 0.9) -> Detection:
    return Detection(np.array([x, y, z]), np.array([0.4, 0.5, 1.7]), 0.0, 0.95, 200)


def obs(x: float, y: float, n: int = 200) -> Observation:
    d = det(x, y)
    d.n_points = n
    return Observation(np.array([x, y]), 0.9, d)


def tracking_cfg(**over):
    return load_config(None, {"tracking": over}).tracking


@pytest.mark.parametrize("kind", ["ukf", "pf"])
def test_lifecycle_and_people_standing_still(kind: str):
    """Tentative -> confirmed after confirm_hits; two people crossing keep their ids; a person standing still for
    10 s keeps the same track; a person gone is lost, then removed."""
    tr = Tracker(tracking_cfg(filter=kind))
    ns = lambda k: int(k * 1e8)  # 10 Hz  # noqa: E731
    states = []
    for k in range(30):  # A walks +x at 1 m/s, B walks -x: they cross at k = 15, 1 m apart in y
        out = tr.step(ns(k), [obs(1.5 + 0.1 * k, 0.5), obs(4.5 - 0.1 * k, -0.5)], [])
        states.append(sorted(t.state.value for t in out))
    assert states[0] == ["tentative", "tentative"] and states[3] == ["confirmed", "confirmed"]
    ids = {t.track_id: t.position_m[0] for t in out}
    assert len(ids) == 2
    a = min(ids, key=lambda i: -ids[i])  # A is now the one at larger x
    assert a == 1, "the people's ids swapped when they crossed"
    for k in range(30, 130):  # A stands still for 10 s, B leaves
        out = tr.step(ns(k), [obs(4.4, 0.5)], [])
    live = {t.track_id: t for t in out}
    assert live[1].state == TrackState.CONFIRMED and np.linalg.norm(live[1].velocity_mps) < 0.1
    assert 2 not in live, "a person gone for 10 s is removed"
    for k in range(130, 137):
        out = tr.step(ns(k), [], [])
    assert out[0].state == TrackState.LOST


def test_weak_clusters_keep_a_confirmed_track_but_do_not_bring_back_a_lost_one():
    """A person the classifier doubts keeps their track through weak clusters; a lost track, coasting, is not
    revived by a weak cluster (an object) that its prediction runs into."""
    tr = Tracker(tracking_cfg())
    ns = lambda k: int(k * 1e8)  # noqa: E731
    for k in range(10):  # walks +x at 1 m/s, confirmed
        out = tr.step(ns(k), [obs(1.0 + 0.1 * k, 0.0)], [])
    for k in range(10, 20):  # doubted for a second: weak clusters only
        out = tr.step(ns(k), [], [obs(1.0 + 0.1 * k, 0.0)])
    assert out[0].state == TrackState.CONFIRMED and out[0].position_m[0] == pytest.approx(2.9, abs=0.15)
    for k in range(20, 25):  # gone: the track coasts and is lost
        out = tr.step(ns(k), [], [])
    assert out[0].state == TrackState.LOST
    x = float(out[0].position_m[0])
    for k in range(25, 30):  # an object where the coasting track is predicted: weak clusters only
        out = tr.step(ns(k), [], [obs(x + 0.1 * (k - 24), 0.0)])
    assert out[0].state == TrackState.LOST


def test_a_walker_who_stops_dead_keeps_the_track_a_coasting_one_would_take():
    """A walker stops dead (the simulator's people do) 0.6 m short of where someone stood, hidden since: their
    lost track, coasting with a wide spread, explains the walker's detection at a smaller Mahalanobis distance
    than the walker's own track, which overshoots the stop. The negative log-likelihood (tracking.cost:
    likelihood) makes the wide track pay for its spread, and the walker keeps their track; so does the cascade
    (tracking.cascade: confirmed), which assigns the walker's confirmed track before the lost one."""

    def run(cost: str, cascade: str = "none") -> dict:
        tr = Tracker(tracking_cfg(cost=cost, cascade=cascade))
        for k in range(40):
            people = [obs(-2.0 + 0.14 * min(k, 25), 0.0)]  # 1.4 m/s, stopped at x = 1.5 from k = 25
            if k < 15:
                people.append(obs(2.1, 0.1))  # then hidden: their track coasts and is lost
            out = tr.step(int(k * 1e8), people, [])
        return {t.track_id: t for t in out}

    tracks = run("likelihood")
    assert tracks[1].state == TrackState.CONFIRMED and abs(tracks[1].position_m[0] - 1.5) < 0.05
    assert tracks[2].state == TrackState.LOST
    tracks = run("mahalanobis")  # the coasting track takes the walker, whose own track is lost
    assert tracks[2].state == TrackState.CONFIRMED and abs(tracks[2].position_m[0] - 1.5) < 0.05
    tracks = run("mahalanobis", "confirmed")
    assert tracks[1].state == TrackState.CONFIRMED and abs(tracks[1].position_m[0] - 1.5) < 0.05


def test_a_person_hidden_for_seconds_gets_their_own_track_back_whatever_the_cost():
    """Someone walks behind a pillar for 2.5 s and comes out 0.4 m off where their track, coasting, predicts. With
    the negative log-likelihood (tracking.cost: likelihood) the track's spread is charged at most a miss (half the
    gate), so the wide track still takes its person back; charged in full, the spread alone (over a second of
    coasting) cost more than a miss and each return became a new track."""

    def run(cost: str) -> list:
        tr = Tracker(tracking_cfg(cost=cost))
        for k in range(65):
            x = 0.1 * k
            hidden = 20 <= k < 45
            people = [] if hidden else [obs(x, 0.4 if k >= 45 else 0.0)]
            out = tr.step(int(k * 1e8), people, [])
            if k == 44:
                assert [t.state for t in out] == [TrackState.LOST]
                spread = tr.bank.gating()[1][0]
                assert np.log(np.linalg.det(spread) / 0.1**4) > 9.21  # more than the whole gate
        return out

    for cost in ("likelihood", "mahalanobis"):
        out = run(cost)
        assert [t.track_id for t in out] == [1] and out[0].state == TrackState.CONFIRMED, (cost, out)
        assert abs(out[0].position_m[0] - 6.4) < 0.15 and abs(out[0].position_m[1] - 0.4) < 0.1


def test_pieces_of_a_cluster_clustered_again_go_to_the_targets_track_only():
    """Pieces of a cluster clustered again (clustering.retry_factor: the target beside a wall, or the wall's own
    door frames) start no track, and only the target's track, confirmed or lost a while, takes them."""

    def run(piece_track: int | None) -> list:
        tr = Tracker(tracking_cfg())
        ns = lambda k: int(k * 1e8)  # noqa: E731
        door = obs(3.0, 2.0)
        for k in range(10):  # a door frame, in every frame: never a track
            assert tr.step(ns(k), [], [], None, [door], piece_track) == []
        for k in range(10, 20):  # someone walks up, tracked
            out = tr.step(ns(k), [obs(1.0 + 0.1 * (k - 10), 0.0)], [], None, [door], piece_track)
        assert [(t.track_id, t.state) for t in out] == [(1, TrackState.CONFIRMED)]
        for k in range(20, 27):  # beside the wall they are one cluster with it, dropped: their track is lost
            out = tr.step(ns(k), [], [], None, [door], piece_track)
        assert out[0].state == TrackState.LOST
        for k in range(27, 40):  # clustered again, they are a piece
            out = tr.step(ns(k), [], [], None, [obs(2.0, 0.0), door], piece_track)
        return out

    out = run(1)  # their track is the target's: it takes the piece back and follows it
    assert [(t.track_id, t.state) for t in out] == [(1, TrackState.CONFIRMED)]
    assert np.allclose(out[0].position_m[:2], [2.0, 0.0], atol=0.1)
    assert [t.state for t in run(None)] == [TrackState.LOST]
    assert [t.state for t in run(2)] == [TrackState.LOST]


def test_a_detection_between_a_person_and_someone_hidden_behind_them_goes_to_the_one_in_view():
    """Someone walks behind another person (seen from the sensor) and is hidden for three frames; their track
    coasts, and its spread grows. Then the one in view shows 0.2 m off their own track's prediction, 0.29 m off the
    coasting one's: by the squared Mahalanobis distance alone the coasting track is nearer (2.1 against 2.3) and takes
    it. Behind the one in view, that track is unlikely to be seen (tracking.hidden_cost), so the detection stays with
    the person in front and each track keeps its own person."""

    def run(hidden_cost: float) -> tuple[int, list]:
        tr = Tracker(tracking_cfg(hidden_cost=hidden_cost))
        took = None
        for k in range(30):
            front = np.array([2.6 - 0.06 * k, 1.0 - 0.06 * k])
            behind = np.array([3.1 - 0.07 * k, -1.9 + 0.07 * k])  # crosses behind the one in front
            people = [obs(*(front + (0.0, -0.2 if k == 21 else 0.0)))]
            if not 18 <= k <= 21:
                people.append(obs(*behind))
            out = tr.step(int(k * 1e8), people, [], np.zeros(2))
            if k == 21:
                took = [t.track_id for t in tr.tracks if t.detection is not None]
        ends = [(t.track_id, np.linalg.norm(t.position_m[:2] - front) < 0.2) for t in out]
        return took, ends

    took, ends = run(tracking_cfg().hidden_cost)
    assert took == [1] and ends == [(1, True), (2, False)]
    took, ends = run(0.0)  # the spread alone decides
    assert took == [2]


def test_a_track_born_a_moment_ago_does_not_take_an_established_ones_person():
    """tracking.cascade: a clutter hit beside a walker starts a tentative track, whose gate is wide; then the
    walker, half hidden, shows a piece 0.45 m aside, past their own track's gate. Assigned together, the new track
    takes the piece and becomes a second confirmed track on the walker. With the cascade the walker's track is
    assigned first, takes the piece as a twin, and stays the only one."""

    def run(cascade: str) -> list:
        tr = Tracker(tracking_cfg(cascade=cascade))
        for k in range(30):
            x = 1.0 + 0.1 * k
            people = [obs(x, 0.0)]
            if k == 20:
                people.append(obs(x + 0.2, 0.8))  # a clutter hit: a tentative track
            if 22 <= k <= 24:
                people = [obs(x + 0.1, 0.45, n=100)]  # half hidden: the piece in view lies aside
            out = tr.step(int(k * 1e8), people, [])
        return out

    out = run("confirmed")
    assert [t.track_id for t in out] == [1] and out[0].state == TrackState.CONFIRMED
    assert abs(out[0].position_m[1]) < 0.1
    out = run("none")
    assert [t.track_id for t in out] == [1, 2] and out[1].state != TrackState.TENTATIVE


def test_a_piece_split_off_a_tracked_person_starts_no_track():
    """A person's cluster splits (an arm: a tenth of the points, 0.3 m aside): the piece starts no track beside
    theirs; another person as close, seen whole, does."""
    tr = Tracker(tracking_cfg(fragment_ratio=0.25, twin_m=0))
    ns = lambda k: int(k * 1e8)  # noqa: E731
    for k in range(10):  # walks +x at 1 m/s, confirmed
        out = tr.step(ns(k), [obs(1.0 + 0.1 * k, 0.0)], [])
    for k in range(10, 15):
        out = tr.step(ns(k), [obs(1.0 + 0.1 * k, 0.0), obs(1.0 + 0.1 * k, 0.3, n=20)], [])
        assert [t.track_id for t in out] == [1]
    for k in range(15, 20):  # someone else, whole, comes as close
        out = tr.step(ns(k), [obs(1.0 + 0.1 * k, 0.0), obs(1.0 + 0.1 * k, 0.4, n=150)], [])
    assert [t.track_id for t in out] == [1, 2] and out[1].state == TrackState.CONFIRMED
    tr = Tracker(tracking_cfg(twin_m=0))  # off by default: the piece is tracked (unless it is a twin, below)
    for k in range(10):
        tr.step(ns(k), [obs(1.0 + 0.1 * k, 0.0)], [])
    out = tr.step(ns(10), [obs(2.0, 0.0), obs(2.0, 0.3, n=20)], [])
    assert len(out) == 2


def test_a_detection_right_beside_a_tracked_person_is_that_person():
    """tracking.twin_m: a close person's cluster splits in two halves 0.35 m apart, and the half the track does
    not take starts no track; someone 0.6 m away does. With a tight gate (measurement noise 0.05 m), a person who
    lunges 0.3 m past it is taken by their own track, which keeps its id. Without the rule (twin_m 0), each of
    these starts a second track on the one person."""
    ns = lambda k: int(k * 1e8)  # noqa: E731

    def split(twin_m: float) -> tuple[list, list]:
        tr = Tracker(tracking_cfg(twin_m=twin_m))
        counts, out = [], []
        for k in range(30):
            x = 1.0 + 0.03 * k
            people = [obs(x, 0.0)]
            if 10 <= k < 15:  # the cluster splits: two halves either side of the body's centre
                people = [obs(x, -0.175, n=120), obs(x, 0.175, n=80)]
            if k >= 20:
                people.append(obs(x, 0.6))
            out = tr.step(ns(k), people, [])
            counts.append(len(out))
        return counts, out

    counts, out = split(0.4)
    assert counts[:20] == [1] * 20, "a half of a split cluster started a second track"
    assert [t.track_id for t in out] == [1, 2] and all(t.state == TrackState.CONFIRMED for t in out)
    counts, _ = split(0.0)
    assert counts[14] == 2

    def lunge(twin_m: float) -> list:
        tr = Tracker(tracking_cfg(twin_m=twin_m, measurement_noise_m=0.05))
        x = 1.0
        for k in range(50):
            x += (0.03 if k < 30 else 0.16) + (0.15 if k == 30 else 0.0)
            out = tr.step(ns(k), [obs(x, 0.0)], [])
        return out

    out = lunge(0.4)
    assert [t.track_id for t in out] == [1] and out[0].state == TrackState.CONFIRMED
    assert out[0].position_m[0] == pytest.approx(5.25, abs=0.1)
    assert [t.track_id for t in lunge(0.0) if t.state == TrackState.CONFIRMED] == [2]


def test_a_newcomer_is_judged_on_its_mean_verdict_over_relaxed_after_s():
    """While the target is lost, a candidate's verdicts are averaged over the last relaxed_after_s: one noisy
    frame below the relaxed threshold no longer restarts the wait; a gap in its verdicts does."""
    from lopf.tracking.target import TargetManager

    tm = TargetManager(load_config(None, {}).target, None)
    rec = TrackRecord(7, TrackState.CONFIRMED, 0, 0, 0)
    verdicts = [-0.2, -1.3, -0.4, -1.1, -0.3, -0.6, -0.5]  # every second one under -1 (reid_relax 1)
    for k, v in enumerate(verdicts):
        means, long = tm._mean_verdicts(int(k * 1e8), [(rec, None)], np.array([v]))
    assert long[0] and means[0] == pytest.approx(np.mean(verdicts[1:]))  # the last 0.5 s
    means, long = tm._mean_verdicts(int(15e8), [(rec, None)], np.array([-0.1]))  # after a 0.9 s gap
    assert not long[0] and means[0] == pytest.approx(-0.1)


def test_a_frame_with_50_detections_and_a_gap():
    tr = Tracker(tracking_cfg(max_tracks=20))
    many = [obs(x, y) for x in range(1, 11) for y in range(-2, 3)]  # 50 people 1 m apart
    out = tr.step(0, many, [])
    assert len(out) == 20 and tr.dropped_births == 30
    out = tr.step(int(5e9), many, [])  # 5 s later: prediction capped, nothing breaks
    assert len(out) == 20 and all(np.isfinite(t.position_m).all() for t in out)


def test_particle_filter_follows_a_walker_and_weighs_appearance():
    h = np.array([0.5, 0.5, 0, 0])
    assert hellinger(h, np.array([0, 0, 0.5, 0.5])) == pytest.approx(1.0)
    rng = np.random.default_rng(1)
    bank = ParticleBank(300, 1.5, 0.1, 0.15, 0.25, seed=1)
    assert hellinger(h, h) == pytest.approx(0.0)
    bank.add(np.array([0.0, 0.0]))
    err = []
    for k in range(1, 40):
        bank.predict(0.1)
        truth = np.array([0.12 * k, 0.05 * k])
        bank.update(np.array([0]), (truth + rng.normal(0, 0.05, 2))[None])
        bank.end_frame()
        err.append(np.linalg.norm(bank.position()[0] - truth))
    assert np.mean(err[10:]) < 0.1
    np.testing.assert_allclose(bank.velocity()[0], [1.2, 0.5], atol=0.35)


def follower(**over) -> Follower:
    return Follower.from_config(load_config(None, {"odometry": {"mode": "truth"}, **over}))


def run_sim(name: str, seed: int, f: Follower, frames: int | None = None) -> TrackingMetrics:
    sim = Simulation(make_scenario(name, seed=seed))
    metrics = TrackingMetrics()
    try:
        for i in range(sim.spec.frames if frames is None else frames):
            frame, record = sim.frame(i)
            metrics.add(f.step(frame), label_frame(record))
    finally:
        f.close()
    return metrics


def test_crossing_keeps_the_target():
    m = run_sim("crossing", 11, follower()).summary()
    assert m["tt"] >= 0.95 and m["ids"] == 0 and m["swaps"] == 0
    assert m["MOTA"] > 0.6 and m["IDF1"] > 0.6 and m["target_error_rms_m"] < 0.2


def test_a_passer_by_hidden_behind_the_target_does_not_take_them_in_a_crowd():
    """`crowd` seed 8000 (KISS-ICP): at frame 226 a passer-by walks behind the target, 1 m from the robot, hidden
    for two frames; their coasting track explained the one cluster in view, the target's, at a smaller squared
    Mahalanobis distance than the target's own track, took it, and the target went with the passer-by. Behind the
    target, that track pays tracking.hidden_cost for it. And in `cluttered-4` seed 8000 (frame 33) the person in
    front, the network's weak cluster, stands before the target, who shows beside them: the cluster in view there is
    the target's, and it stays with the target's track."""
    odometry = {"odometry": {"mode": "kiss_icp"}}
    assert run_sim("crowd", 8000, follower(**odometry), 235).summary()["swaps"] == 0
    assert run_sim("crowd", 8000, follower(tracking={"hidden_cost": 0.0}, **odometry), 235).summary()["swaps"] == 1
    m = run_sim("cluttered-4", 8000, follower(**odometry), 60).summary()
    assert m["swaps"] == 0 and m["tt"] > 0.95


def test_a_target_beside_a_wall_keeps_their_track():
    """`crowd` seed 9003: the target stands 1 m from the robot beside a wall and in about every other frame is one
    cluster with it, dropped whole; their track starved and the target was lost and recaptured again and again.
    Clustered again (clustering.retry_factor), they are a piece that continues their track."""
    m = run_sim("crowd", 9003, follower(clustering={"retry_factor": 0.6}), 230).summary()
    assert m["tt"] > 0.98 and m["recaptures"] == 0 and m["swaps"] == 0, m
    m = run_sim("crowd", 9003, follower(clustering={"retry_factor": 0.0}), 230).summary()
    assert m["tt"] < 0.93 and m["recaptures"] >= 3, m


def test_a_persons_position_is_the_bodys_centre_behind_the_near_side_the_sensor_sees():
    """A LiDAR sees a body's near side only: the centroid of its points lies nearer than the body's centre. Moved
    `tracking.centre_offset_m` away from the sensor, the target's position comes closer to the truth."""
    c = body_centres(np.array([[2.0, 0.0, 0.3], [0.0, -4.0, 1.0], [0.0, 0.0, 0.5]]), 0.1)
    assert np.allclose(c, [[2.1, 0.0, 0.3], [0.0, -4.1, 1.0], [0.0, 0.0, 0.5]])
    bias, rms = {}, {}
    for offset in (0.0, 0.08):
        sim, f = Simulation(make_scenario("standing", seed=3)), follower(tracking={"centre_offset_m": offset})
        metrics, short = TrackingMetrics(), []  # how much nearer than the true centre the target is placed
        try:
            for i in range(120):
                frame, record = sim.frame(i)
                result, truth = f.step(frame), label_frame(record)
                metrics.add(result, truth)
                box = next(b for b in truth.objects if b.target)
                if result.target.status == TargetStatus.TRACKING:
                    short.append(np.hypot(*box.center_m[:2]) - np.hypot(*result.target.position_sensor_m[:2]))
        finally:
            f.close()
        assert metrics.summary()["tt"] > 0.9 and len(short) > 80
        bias[offset], rms[offset] = float(np.mean(short)), metrics.summary()["target_error_rms_m"]
    assert bias[0.0] > 0.05 and abs(bias[0.08]) < 0.03 and rms[0.08] < rms[0.0], (bias, rms)


def test_selection_by_position_and_by_id():
    sim = Simulation(make_scenario("crossing", seed=11))
    frame, record = sim.frame(0)
    truth = label_frame(record)
    other = next(b for b in truth.objects if b.is_person and not b.target)
    f = follower(target={"select": "position", "at": [float(other.center_m[0]), float(other.center_m[1])]})
    for i in range(6):
        frame, _ = sim.frame(i)
        r = f.step(frame)
    f.close()
    assert r.target.status == TargetStatus.TRACKING
    assert np.linalg.norm(r.target.position_sensor_m[:2] - label_frame(sim.frame(5)[1]).objects[0].center_m[:2]) > 0
    picked = r.target.position_sensor_m[:2]
    now = {b.id: b.center_m[:2] for b in label_frame(sim.frame(5)[1]).objects if b.is_person}
    assert min(now, key=lambda k: np.linalg.norm(now[k] - picked)) == other.id
    f = follower(target={"select": "id", "id": 2})
    for i in range(6):
        r = f.step(sim.frame(i)[0])
    f.close()
    assert r.target.target_id == 2


def test_automatic_selection_takes_the_person_in_front_of_a_companion_as_near():
    """target.grab_bearing_weight: of two people side by side, the one 2.0 m straight ahead and a companion 1.95 m
    away 18 degrees off, the one in front is followed (the nearest alone, weight 0, takes the companion); of one
    2.8 m ahead and one 1.2 m away 30 degrees off, the near one. Then the real scene where it happened:
    `side-by-side` seed 3000, the target 1.55 m ahead and its companion's centroid 1.54 m away, 23 degrees off."""

    def picked(people: list, weight: float) -> np.ndarray:
        states = _target_run([people] * 5, {"grab_bearing_weight": weight})
        return states[-1].position_world_m[:2]

    side = [obs(1.85, -0.6), obs(2.0, 0.0)]
    np.testing.assert_allclose(picked(side, 1.0), [2.0, 0.0], atol=0.05)
    np.testing.assert_allclose(picked(side, 0.0), [1.85, -0.6], atol=0.05)
    far_ahead = [obs(2.8, 0.0), obs(1.2 * np.cos(0.52), 1.2 * np.sin(0.52))]
    np.testing.assert_allclose(picked(far_ahead, 1.0), far_ahead[1].xy, atol=0.05)
    sim = Simulation(make_scenario("side-by-side", seed=3000))
    for weight, on_target in ((1.0, True), (0.0, False)):
        f = follower(target={"grab_bearing_weight": weight})
        for i in range(5):
            frame, record = sim.frame(i)
            r = f.step(frame)
        f.close()
        target = next(b for b in label_frame(record).objects if b.target)
        assert (np.linalg.norm(r.target.position_sensor_m[:2] - target.center_m[:2]) < 0.3) == on_target, weight


def test_recapture_after_leaving_keeps_the_target_id():
    """The target leaves through a door for over 5 s and comes back: the re-identifier takes back the same
    person under the same target id."""
    f = follower()
    m = run_sim("leave-reenter", 12, f).summary()
    assert m["returns"] >= 1 and m["returns_recaptured"] == m["returns"]
    assert m["recaptures_wrong"] == 0 and m["ids"] == 0 and m["swaps"] == 0
    assert f.reid.trainings >= 1


def test_far_away_the_own_track_coming_back_alone_is_taken_without_the_reidentifier():
    """A person walks away down a corridor from a standing robot. With outlier removal out to every range (the
    paper's), from 8-10 m on their clusters come and go and their track goes lost and back; the re-identifier,
    which knows them from nearer, is slow to accept them there. With nobody else near, lopf takes the own track
    back at once, under the same id; asking the re-identifier takes them back later (seed 35: TT 0.76 against
    0.71)."""
    paper = {"max_range_m": 0.0}
    alone = run_sim("corridor-range", 35, follower(outliers=paper), frames=150).summary()
    asking = run_sim("corridor-range", 35, follower(outliers=paper, target={"alone_return_s": 0.0}), frames=150)
    asking = asking.summary()
    assert alone["recaptures"] >= 1 and alone["recaptures_wrong"] == 0 and alone["ids"] == 0
    assert alone["tt"] >= 0.7 and alone["tt"] > asking["tt"] + 0.03, (alone["tt"], asking["tt"])


def test_a_person_walking_away_is_tracked_beyond_25_m():
    """`corridor-range` walks the person away to 31 m. With the region of interest out to 32 m (the default),
    they are tracked 25-31 m away in most frames in which they are in view (10 points or more: two rings; seed 40:
    0.78 of 23 frames); with the earlier 25 m they are lost as they pass 25 m (0.04)."""

    def far_tracked(max_range: float) -> tuple[int, float]:
        f = follower(roi={"max_range_m": max_range})
        sim = Simulation(make_scenario("corridor-range", seed=40))
        seen = hit = 0
        try:
            for i in range(sim.spec.frames):
                frame, record = sim.frame(i)
                r = f.step(frame)
                tgt = next(b for b in label_frame(record).objects if b.target)
                far = 25.0 < np.hypot(*tgt.center_m[:2]) and (tgt.num_points or 0) >= 10
                if far:
                    seen += 1
                    pos = r.target.position_sensor_m
                    tracked = r.target.status in (TargetStatus.TRACKING, TargetStatus.REACQUIRED)
                    hit += int(tracked and pos is not None and np.linalg.norm(pos[:2] - tgt.center_m[:2]) < 0.5)
        finally:
            f.close()
        return seen, hit / max(seen, 1)

    seen, now = far_tracked(load_config(None, {}).roi.max_range_m)
    _, before = far_tracked(25.0)
    assert seen >= 15, "the person was hardly in view beyond 25 m: nothing was tested"
    assert now >= 0.7 and before <= 0.2, (seen, now, before)


def _target_run(steps, target_over=None, reid=None, tracking_over=None):
    """Tracker and target manager on world-frame observations, the sensor at the origin and no
    re-identifier (or `reid`): `steps` is a list of observation lists, one a frame at 10 Hz. Returns the target
    states."""
    from lopf.tracking.target import TargetManager

    tr = Tracker(tracking_cfg(**(tracking_over or {})))
    tm = TargetManager(load_config(None, {"target": target_over or {}}).target, reid)
    out = []
    for k, people in enumerate(steps):
        tracks = tr.step(int(k * 1e8), people, [])
        out.append(tm.step(int(k * 1e8), tr.tracks, tracks, np.eye(4)))
    return out


def test_without_a_model_the_lost_target_is_looked_for_by_position_past_the_gates_largest_size():
    """The target stands, unseen for 5 s, and is seen again 1 m on. By then the gate has reached its largest size,
    where the whole scene is searched with the re-identifier; while it has no model yet, the target is taken back
    by position, within the gate (it was never taken back at all)."""
    steps = [[] if 20 < k < 70 else [obs(1.5 + 1.0 * (k >= 70), 0.0)] for k in range(110)]
    reid = Reidentifier(load_config(None, {"reid": {"min_positive": 1000}}).reid)  # never a model
    try:
        states = _target_run(steps, reid=reid)
    finally:
        reid.close()
    assert not reid.ready
    assert states[60].status == TargetStatus.LOST
    assert states[-1].status in (TargetStatus.TRACKING, TargetStatus.REACQUIRED)
    assert np.linalg.norm(states[-1].position_world_m[:2] - [2.5, 0.0]) < 0.2


def test_the_lost_targets_gate_moves_on_for_coast_s_then_stays():
    """target.coast_s: the target walks +x at 1 m/s and vanishes; the gate's centre (the target's reported
    position) moves on with their last velocity until 1 s after they are declared lost (0.4 s unseen), then
    stays, while the gate grows; it does not run on at walking speed for as long as the target stays lost."""
    steps = [[obs(1.5 + 0.1 * k, 0.0)] if k < 20 else [] for k in range(50)]
    for coast_s, moved in ((1.0, 1.45), (100.0, 3.0)):
        states = _target_run(steps, {"coast_s": coast_s})
        assert states[25].status == TargetStatus.LOST
        last_seen = states[19].position_world_m[0]
        assert states[49].position_world_m[0] - last_seen == pytest.approx(moved, abs=0.25), coast_s


def test_a_track_right_on_the_target_is_not_taken_for_someone_else():
    """target.other_min_m: while the target is tracked, a confirmed track 0.3 m from it (a second track on the
    target's own split cluster) is not put among the other people, whom the lost target is never taken back
    for without a clear verdict; one 0.8 m away is, and stays there when it comes near."""
    steps = []
    for k in range(40):
        people = [obs(3.0, 0.0)]
        if 10 <= k < 30:  # someone beside the target, who then walks up to 0.3 m
            people.append(obs(3.0, max(0.8 - 0.05 * max(k - 20, 0), 0.3)))
        steps.append(people)
    from lopf.tracking.target import TargetManager

    tr = Tracker(tracking_cfg(twin_m=0))  # the tracker lets both be tracks
    for min_m, expected in ((0.5, {2}), (0.0, {2})):
        tr.reset()
        tm = TargetManager(load_config(None, {"target": {"other_min_m": min_m}}).target, None)
        for k, people in enumerate(steps):
            tracks = tr.step(int(k * 1e8), people, [])
            tm.step(int(k * 1e8), tr.tracks, tracks, np.eye(4))
        assert tm.others == expected
    # a second track born right on the target
    steps = [[obs(3.0, 0.0)] + ([obs(3.0, 0.3)] if k >= 10 else []) for k in range(30)]
    for min_m, expected in ((0.5, set()), (0.0, {2})):
        tr.reset()
        tm = TargetManager(load_config(None, {"target": {"other_min_m": min_m}}).target, None)
        for k, people in enumerate(steps):
            tracks = tr.step(int(k * 1e8), people, [])
            tm.step(int(k * 1e8), tr.tracks, tracks, np.eye(4))
        assert tm.status == TargetStatus.TRACKING and tm.track_id == 1
        assert tm.others == expected, min_m


def _looking(rng, looks: dict, x: float, y: float, tall: bool, n: int = 300) -> Detection:
    """A detection of one of two people who look apart: tall in light clothes, or short in dark ones."""
    h, shade = (1.85, 70.0) if tall else (1.55, 8.0)
    return Detection(
        np.array([x, y, 0.9]),
        np.array([0.35, 0.5, h]) + rng.normal(0, 0.02, 3),
        0.0,
        0.95,
        n,
        features=np.r_[n, np.hypot(x, y), looks[tall] + rng.normal(0, 0.005, N_SHAPE)],
        top_m=h + rng.normal(0, 0.02),
        intensity_profile=np.array([shade, shade]) + rng.normal(0, 2, 2),
    )


def _reid_run(steps, over: dict) -> tuple[list, object]:
    """Tracker, target manager and a re-identifier trained in the frame loop and used at once, on world-frame
    observations at 10 Hz with the sensor at the origin; `over`: the config sections changed. Returns the target
    states and the target manager."""
    from lopf.tracking.target import TargetManager

    cfg = load_config(None, {**over, "reid": {"background": False, "activation_s": 0.0, "min_positive": 10}})
    reid = Reidentifier(cfg.reid)
    tr, tm = Tracker(cfg.tracking), TargetManager(cfg.target, reid)
    out = []
    try:
        for k, people in enumerate(steps):
            tracks = tr.step(int(k * 1e8), people, [])
            out.append(tm.step(int(k * 1e8), tr.tracks, tracks, np.eye(4)))
    finally:
        reid.close()
    return out, tm


def test_a_swap_at_an_encounter_is_undone_by_the_reidentifier():
    """target.encounter_*: the target (tall, light clothes) and a passer-by (short, dark) walk into each other,
    are one cluster for half a second, and both turn back: the target's track, going on as it was, takes the
    passer-by, and the passer-by's takes the target. Once the two stand 0.8 m apart, the re-identifier's verdicts
    on both tracks over three frames move the target back to the right track; without the check
    (encounter_m 0) lopf follows the passer-by. The swap is made with one assignment over all tracks (tracking.cascade:
    none): with the default cascade the target's track, confirmed, is assigned first when they part, takes the
    target, and no swap happens."""

    rng = np.random.default_rng(3)
    looks = {True: rng.uniform(0, 0.05, N_SHAPE), False: rng.uniform(0, 0.05, N_SHAPE)}  # two shapes

    def person(x: float, y: float, tall: bool, n: int = 300) -> Observation:
        return Observation(np.array([x, y]), 0.9, _looking(rng, looks, x, y, tall, n))

    steps = []
    for k in range(110):
        if k < 60:  # the target stands, tracked; the passer-by stands 3 m to the side
            ya, yb = 0.0, 3.0
        else:  # both walk towards each other at 1 m/s, meet at y = 1.5 (k = 75), and turn back
            s = 0.1 * (k - 60)
            ya, yb = (s, 3.0 - s) if k < 75 else (3.0 - s, s)
        if 72 <= k < 78:  # one cluster for both
            steps.append([person(3.0, 0.5 * (ya + yb), tall=True, n=600)])
        else:
            steps.append([person(3.0, ya, tall=True), person(3.0, yb, tall=False)])

    def run(encounter_m: float, cascade: str = "none") -> list:
        target = {"encounter_m": encounter_m, "reid_swap_margin": 0.0}  # the check alone
        out, tm = _reid_run(steps, {"tracking": {"cascade": cascade}, "target": target})
        assert tm.reid.ready
        return out, tm

    def target_y(k: int) -> float:
        return 0.0 if k < 60 else (0.1 * (k - 60) if k < 75 else 3.0 - 0.1 * (k - 60))

    states, tm = run(0.5)
    assert tm.corrections == 1
    for k in range(95, 110):
        assert states[k].target_id == 1
        assert abs(states[k].position_world_m[1] - target_y(k)) < 0.3, f"frame {k}: following the passer-by"
    states, tm = run(0.0)
    assert abs(states[-1].position_world_m[1] - target_y(109)) > 1.0, "no swap: nothing was tested"
    states, tm = run(0.0, "confirmed")
    assert all(abs(states[k].position_world_m[1] - target_y(k)) < 0.3 for k in range(80, 110))


def test_the_own_track_back_on_a_passer_by_is_refused_for_the_one_the_reidentifier_knows():
    """target.reid_swap_margin: a passer-by (short, dark) walks up to the standing target (tall, light); for half a
    second the two are one cluster, which the passer-by's track takes, and the target's track coasts, lost. When
    they part, the two tracks come back crosswise: the target's own track on the passer-by, who walks back, and
    the passer-by's on the target. The re-identifier scores the target's own track low and the other high: the
    target goes with the other track and keeps its id. With the margin 0 lopf takes the own track back and
    follows the passer-by."""
    from lopf.tracking.target import TargetManager

    rng = np.random.default_rng(5)
    looks = {True: rng.uniform(0, 0.05, N_SHAPE), False: rng.uniform(0, 0.05, N_SHAPE)}

    def run(margin: float) -> tuple[list, TargetManager]:
        cfg = load_config(
            None,
            {
                "target": {"select": "id", "id": 1, "reid_swap_margin": margin},
                "reid": {"background": False, "activation_s": 0.0, "min_positive": 10},
            },
        )
        reid = Reidentifier(cfg.reid)
        tm = TargetManager(cfg.target, reid)
        out = []
        try:
            for k in range(100):
                stamp = int(k * 1e8)
                py = 3.0 - 0.1 * max(k - 50, 0) if k < 78 else 0.2 + 0.1 * (k - 78)  # walks up to 0.2 m, back
                target = (np.array([3.0, 0.0]), True)
                passer = (np.array([3.0, py]), False)
                if 72 <= k < 78:  # one cluster for both, taken by the passer-by's track
                    mid = np.array([3.0, 0.5 * py])
                    rows = [(1, TrackState.LOST, target[0], None), (2, TrackState.CONFIRMED, mid, (mid, False))]
                elif k >= 78:  # crosswise
                    rows = [(1, TrackState.CONFIRMED, passer[0], passer), (2, TrackState.CONFIRMED, target[0], target)]
                else:
                    rows = [(1, TrackState.CONFIRMED, target[0], target), (2, TrackState.CONFIRMED, passer[0], passer)]
                records, tracks = [], []
                for tid, state, xy, seen in rows:
                    d = None if seen is None else _looking(rng, looks, *seen[0], seen[1])
                    records.append(TrackRecord(tid, state, 0, stamp, stamp, detection=d))
                    tracks.append(Track(tid, state, np.array([*xy, 0.9]), np.zeros(2)))
                out.append(tm.step(stamp, records, tracks, np.eye(4)))
            assert reid.ready
        finally:
            reid.close()
        return out, tm

    states, tm = run(1.0)
    assert any(s.status == TargetStatus.LOST for s in states), "the target was never lost: nothing was tested"
    assert tm.swaps_undone == 1 and tm.track_id == 2
    for k in range(80, 100):
        assert states[k].target_id == 1
        assert np.linalg.norm(states[k].position_world_m[:2] - [3.0, 0.0]) < 0.3, f"frame {k}: the passer-by"
    states, tm = run(0.0)
    assert tm.swaps_undone == 0 and np.linalg.norm(states[-1].position_world_m[:2] - [3.0, 0.0]) > 1.0


def test_someone_who_hides_the_lost_target_is_not_taken_for_it():
    """The target stands 3 m ahead; a passer-by crosses 0.7 m in front of them and hides them for 0.8 s. With no
    re-identifier to ask, the passer-by, who was seen beside the target, is not taken back for it (by position
    they are the nearest person to where the target was); the target, seen again, is."""
    steps = []
    for k in range(60):
        y = -2.5 + 0.1 * max(k - 10, 0)  # the passer-by walks +y at 1 m/s from k = 10, in front from k = 32
        people = [obs(2.3, y)]
        if abs(y) > 0.4:  # hidden while the passer-by is in the line of sight
            people.append(obs(3.0, 0.0))
        steps.append(people)
    states = _target_run(steps)
    assert any(s.status == TargetStatus.LOST for s in states), "the target was never lost: nothing was tested"
    for k, s in enumerate(states[3:], 3):
        if s.status in (TargetStatus.TRACKING, TargetStatus.REACQUIRED):
            assert np.linalg.norm(s.position_world_m[:2] - [3.0, 0.0]) < 0.3, f"frame {k}: following the passer-by"
    assert states[-1].status in (TargetStatus.TRACKING, TargetStatus.REACQUIRED)


def test_someone_merged_with_the_lost_target_waits_for_the_own_track():
    """A passer-by walks up beside the standing target; for a second the two are one cluster between them, which
    the passer-by's track takes, and the target's track is lost. With no re-identifier, the passer-by is not
    taken back for the target while the target's own track may still come back: and it does."""
    steps = []
    for k in range(70):
        y = min(-2.5 + 0.1 * max(k - 10, 0), -0.45)  # the passer-by comes to stand 0.45 m beside the target
        if k >= 45:
            y = -0.45 - 0.1 * (k - 45)  # and leaves the way they came
        if 30 <= k < 42 and y > -0.5:
            people = [obs(3.0, 0.75 * y, n=600)]  # one cluster for both, most of it the passer-by
        else:
            people = [obs(3.0, y), obs(3.0, 0.0)]
        steps.append(people)
    states = _target_run(steps)
    assert any(s.status == TargetStatus.LOST for s in states), "the target was never lost: nothing was tested"
    assert np.linalg.norm(states[-1].position_world_m[:2] - [3.0, 0.0]) < 0.3, "the target went with the passer-by"
    assert states[-1].status in (TargetStatus.TRACKING, TargetStatus.REACQUIRED)


def test_a_track_that_slid_onto_a_passer_by_in_a_merge_hands_the_target_over_when_they_part():
    """target.merge_*: the target stands; a passer-by walks behind them (hidden), turns, and walks through them
    towards the sensor: the two are one cluster, then the passer-by hides the target, and the target's track,
    taking what it sees, goes with the passer-by. When the target is seen again, the one of the two tracks that
    fits the target's motion before the merge (standing) is the target. A passer-by who walks on behind the
    target, the tracks parting the right way, moves nothing."""

    def scene(turns: bool) -> list:
        steps = []
        for k in range(70):
            target = (3.0, 0.0)
            if k < 25 or not turns:
                passer = (3.3, 2.0 - 0.1 * max(k - 5, 0))
            else:
                passer = (3.3 - 0.1 * (k - 25), 0.0)
            if abs(passer[1]) < 0.4 and passer[0] > 3.2:
                people = [obs(*target)]  # behind the target
            elif passer[0] > 2.7:
                people = [obs(*target), obs(*passer)] if passer[0] > 3.2 else [obs(0.5 * (3.0 + passer[0]), 0.0, 400)]
            elif passer[0] > 2.0:
                people = [obs(*passer)]  # in front: the target is hidden
            else:
                people = [obs(*target), obs(*passer)]
            steps.append(people)
        return steps

    for merge_m, on_target in ((0.35, True), (0.0, False)):
        states = _target_run(scene(turns=True), {"merge_m": merge_m})
        at = [s.position_world_m[:2] for s in states[45:]]
        assert all((np.linalg.norm(p - [3.0, 0.0]) < 0.3) == on_target for p in at), merge_m
        assert all(s.target_id == 1 for s in states[45:])
    from lopf.tracking.target import TargetManager

    tr = Tracker(tracking_cfg())
    tm = TargetManager(load_config(None, {}).target, None)
    for k, people in enumerate(scene(turns=False)):
        tracks = tr.step(int(k * 1e8), people, [])
        state = tm.step(int(k * 1e8), tr.tracks, tracks, np.eye(4))
        assert k < 3 or np.linalg.norm(state.position_world_m[:2] - [3.0, 0.0]) < 0.3, k
    assert tm.merges >= 1 and tm.splits == 0 and tm.track_id == 1  # noticed, and the tracks parted right


def test_two_tracks_that_kept_their_clusters_and_parted_crosswise_hand_the_target_over():
    """target.merge_seen_m: the target walks towards the sensor and stops as a crosser walks through them; both
    tracks keep a cluster every frame, but part crosswise: the target's track goes on with the crosser, the
    crosser's stands where the target stopped. Once they stand merge_apart_m apart, the pairing with the two
    motions before they met (walking towards the sensor, walking across) hands the target to the crosser's old
    track. When they part the right way, nothing moves."""
    from lopf.tracking.target import TargetManager

    def run(swapped: bool, seen_m: float) -> tuple[list, TargetManager]:
        cfg = load_config(None, {"target": {"select": "id", "id": 1, "merge_seen_m": seen_m}}).target
        tm = TargetManager(cfg, None)
        out = []
        for k in range(40):
            target = (np.array([max(2.5 + 0.11 * (18 - k), 2.5), 0.0]), np.array([-1.1 if k < 18 else 0.0, 0.0]))
            crosser = (np.array([2.5, -2.4 + 0.12 * k]), np.array([0.0, 1.2]))
            one, two = (crosser, target) if swapped and k >= 20 else (target, crosser)
            stamp = int(k * 1e8)
            records, tracks = [], []
            for tid, (xy, v) in ((1, one), (2, two)):
                records.append(TrackRecord(tid, TrackState.CONFIRMED, 0, stamp, stamp, detection=det(*xy)))
                tracks.append(Track(tid, TrackState.CONFIRMED, np.array([*xy, 0.9]), v))
            state = tm.step(stamp, records, tracks, np.eye(4))
            out.append(np.linalg.norm(state.position_world_m[:2] - target[0]))
        return out, tm

    errors, tm = run(swapped=True, seen_m=0.35)
    assert tm.merges >= 1 and tm.splits == 1 and tm.track_id == 2 and tm.target_id == 1
    assert max(errors[30:]) < 0.3, "the target was not handed back to the crosser's old track"
    errors, _ = run(swapped=True, seen_m=0.0)
    assert min(errors[30:]) > 0.5  # without the check it stays with the crosser
    errors, tm = run(swapped=False, seen_m=0.35)
    assert tm.merges >= 1 and tm.splits == 0 and tm.track_id == 1 and max(errors) < 0.3


def test_a_target_who_turns_on_the_spot_is_taken_back_on_the_track_that_took_them_up():
    """The target walks across at 1.2 m/s and turns back at 1.4 m/s: the filter's prediction runs on, a new
    track takes the person up, and the target's own track is lost. That track, born inside the gate about when
    the target was lost, with nobody else near, is the target's track started anew: taken back at once, with the
    target's id. With `target.alone_return_s` 0 the gate's centre, running on the other way, never holds it. (With
    `tracking.twin_m` at its default, 0.6 m, the own track takes the person up past its gate, lagging the turn
    by up to 0.5 m for a second, and the target is never lost; the restart is tested with 0.4 m, where the turn
    outruns the track.)"""
    steps, y = [], -1.5
    for k in range(60):
        y += 0.1 * (1.2 if k < 30 else -1.4)
        steps.append([obs(2.5, y)])
    states = _target_run(steps)
    assert all(s.status == TargetStatus.TRACKING and s.target_id == 1 for s in states[2:])
    off = [abs(s.position_world_m[1] - st[0].xy[1]) for s, st in zip(states[2:], steps[2:], strict=True)]
    assert max(off) < 0.5 and max(off[38:]) < 0.1  # lags through the turn by up to half a metre, then holds
    twin = {"twin_m": 0.4}
    states = _target_run(steps, tracking_over=twin)
    assert any(s.status == TargetStatus.LOST for s in states), "the target was never lost: nothing was tested"
    lost = next(k for k, s in enumerate(states) if s.status == TargetStatus.LOST)
    assert states[lost + 1].status == TargetStatus.REACQUIRED
    for k in range(lost + 1, 60):
        assert states[k].target_id == 1 and abs(states[k].position_world_m[1] - steps[k][0].xy[1]) < 0.3, k
    assert _target_run(steps, {"alone_return_s": 0.0}, tracking_over=twin)[-1].status == TargetStatus.LOST


def test_a_track_born_in_the_gate_at_the_loss_stays_in_it_for_the_reidentifier():
    """target.births_in_gate: the target (tall, light clothes) walks across at 1.2 m/s and turns back at 2 m/s;
    the own track overshoots and is lost, a new track takes the person up inside the gate, and the gate's centre
    coasts on the other way, faster away from the person than it grows. The re-identifier scores the new track
    about +1 from the first frame; it is taken back at once, with the restart rule off (alone_return_s 0), because
    it was born inside the gate. Without the rule it stays outside the gate until the gate covers the scene."""

    rng = np.random.default_rng(5)
    looks = {True: rng.uniform(0, 0.05, N_SHAPE), False: rng.uniform(0, 0.05, N_SHAPE)}

    def person(x: float, y: float, tall: bool) -> Observation:
        return Observation(np.array([x, y]), 0.9, _looking(rng, looks, x, y, tall))

    steps = []
    for k in range(100):  # someone else stands 3 m aside: the re-identifier's negatives
        y = 0.0 if k < 60 else (0.12 * (k - 60) if k < 75 else 1.8 - 0.2 * (k - 75))
        steps.append([person(3.0, y, True), person(3.0, -3.0, False)])

    def run(births: bool) -> list:
        target = {"births_in_gate": births, "alone_return_s": 0.0}
        tracking = {"twin_m": 0.4}  # the turn outruns the own track (as in the restart test)
        return _reid_run(steps, {"target": target, "tracking": tracking})[0]

    states = run(True)
    lost = next(k for k, s in enumerate(states) if s.status == TargetStatus.LOST)
    assert states[lost + 1].status == TargetStatus.REACQUIRED and states[lost + 1].target_id == 1
    for k in range(lost + 1, 100):
        assert abs(states[k].position_world_m[1] - steps[k][0].xy[1]) < 0.3, k
    states = run(False)
    assert all(s.status == TargetStatus.LOST for s in states[lost : lost + 20])


def test_someone_who_vanished_where_a_track_comes_back_is_not_taken_for_the_lost_target():
    """The target stands 3 m ahead and is hidden from k = 20; a passer-by jogging past 1.4 m from them is hidden
    at k = 22 and stops there, unseen. When they are seen again, 1 s later, their own track has coasted on, and
    the target's lost track takes them up: it came back where someone else vanished, nearer to them than to the
    target, so it is not taken back as the target alone (nor is a track born there). The target, seen again at
    k = 50, is."""
    steps = []
    for k in range(70):
        people = [obs(3.0, 0.0)] if k < 20 or k >= 50 else []
        if k < 22 or k >= 32:
            people.append(obs(1.9, min(-5.2 + 0.2 * k, -0.8)))
        steps.append(people)
    states = _target_run(steps)
    assert any(s.status == TargetStatus.LOST for s in states[20:50]), "the target was never lost: nothing was tested"
    for k, s in enumerate(states[3:], 3):
        assert np.linalg.norm(s.position_world_m[:2] - [3.0, 0.0]) < 0.3, f"frame {k}: on the passer-by"
    assert states[-1].status in (TargetStatus.TRACKING, TargetStatus.REACQUIRED)


def test_reid_without_other_people_and_in_the_background():
    """With only the target's samples and the shipped negatives, the SVM tells the target from another person;
    training runs in a thread and its model is used only from activation_s on."""
    rng = np.random.default_rng(0)
    target = rng.normal(0, 1, (40, N_SHAPE + N_CUES))
    target[:, N_SHAPE] += 1.8  # a tall person
    cfg = load_config(None, {"reid": {"min_positive": 10, "activation_s": 0.5}}).reid
    reid = Reidentifier(cfg)
    assert len(reid.fixed) > 100 and reid.fixed.shape[1] == N_SHAPE + N_CUES
    model = fit_model(target, reid.fixed, np.full(len(reid.fixed), 0.5), 10.0)
    assert (model.decision(target) > 0).mean() > 0.9
    assert (model.decision(reid.fixed) < 0).mean() > 0.9

    def d_of(row):
        return Detection(
            np.array([2.0, 0, 0.9]), np.array([0.4, 0.5, 1.7]), 0, 0.9, 200, features=np.r_[0, 0, row[:N_SHAPE]]
        )

    for k in range(12):
        reid.observe(int(k * 3e8), d_of(rng.normal(0, 1, N_SHAPE + N_CUES)), [])
    reid.tick(int(3.6e9))
    assert not reid.ready  # training started, not yet active
    reid.tick(int(4.2e9))
    assert reid.ready and reid.trainings == 1 and reid.train_ms[0] < 500
    reid.close()


def test_reid_retrains_when_the_target_is_lost_with_samples_it_has_not_seen():
    """The first model knows the target from its first samples only (close up). Samples taken since, of the
    target as it looks farther away, are learnt when the target is lost (`refresh`), not 30 s later; a loss with
    nothing new to learn trains nothing."""
    rng = np.random.default_rng(1)
    cfg = load_config(None, {"reid": {"min_positive": 10, "min_interval_s": 1.0, "background": False}}).reid
    reid = Reidentifier(cfg)

    def d_of(row):
        return Detection(
            np.array([2.0, 0, 0.9]), np.array([0.4, 0.5, 1.7]), 0, 0.9, 200, features=np.r_[0, 0, row[:N_SHAPE]]
        )

    near, far = rng.normal(0, 1, (12, N_SHAPE + N_CUES)), rng.normal(0, 1, (20, N_SHAPE + N_CUES))
    near[:, N_SHAPE] += 1.8
    far[:, :N_SHAPE] += 1.5  # the same person, their shape seen differently
    far[:, N_SHAPE] += 1.8
    for k, row in enumerate(near):
        reid.observe(int(k * 3e8), d_of(row), [])
    reid.tick(int(3.6e9))
    assert reid.ready and reid.trainings == 1
    for k, row in enumerate(far):
        reid.observe(int(4e9 + k * 3e8), d_of(row), [])
    probe = [d_of(row) for row in far[-5:]]
    before = reid.scores(probe)
    reid.tick(int(11e9))
    assert reid.trainings == 1  # not due yet (retrain_s 30), nobody new seen
    reid.refresh()
    reid.tick(int(11.1e9))
    assert reid.trainings == 2
    after = reid.scores(probe)
    assert (after > 0).all() and after.mean() > before.mean(), (before, after)
    reid.refresh()
    reid.tick(int(15e9))
    assert reid.trainings == 2  # nothing new since: no training
    reid.close()


def test_odometry_poses_files_and_failures(tmp_path):
    tum = tmp_path / "poses.txt"
    tum.write_text("# stamp x y z qx qy qz qw\n0.0 0 0 0 0 0 0 1\n0.1 1 2 0 0 0 0.7071068 0.7071068\n")
    stamps, T = read_poses(tum)
    assert stamps.tolist() == [0.0, 0.1] and T[1, :2, 3].tolist() == [1.0, 2.0]
    np.testing.assert_allclose(T[1, :3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-6)
    kitti = tmp_path / "kitti.txt"
    kitti.write_text("1 0 0 5 0 1 0 0 0 0 1 0\n")
    assert read_poses(kitti)[1][0, 0, 3] == 5.0
    (tmp_path / "bad.txt").write_text("1 2 3\n")
    with pytest.raises(ConfigError, match="bad.txt"):
        read_poses(tmp_path / "bad.txt")
    # KISS-ICP follows the simulated robot; a frame of three points fails, is extrapolated and counted
    sim = Simulation(make_scenario("standing", seed=4))
    odo = Odometry(load_config(None, {"odometry": {"mode": "kiss_icp"}}).odometry)
    first, err = None, []
    for i in range(25):
        frame, _ = sim.frame(i)
        truth, frame.T_world_sensor = frame.T_world_sensor, None
        if i == 15:
            frame.points = frame.points[:3]
        pose = odo.pose(frame)
        first = truth if first is None else first
        if i != 15:
            rel = np.linalg.inv(first) @ truth
            err.append(np.linalg.norm(pose[:2, 3] - rel[:2, 3]))
    assert odo.failures == 1
    assert max(err) < 0.35 and np.median(err) < 0.2, np.round(err, 2)


def test_odometry_refuses_a_motion_the_robot_cannot_make():
    """A frame that registers 2 frames ahead of its time (the robot would have moved at 4 m/s) is within
    max_jump_m of the motion so far, so only bounds on speed and turn rate find it: with a robot's own bounds
    (3 m/s, 4 rad/s) the frame fails and its pose is extrapolated. Without them accepted jumps add up (they ran
    the world frame away at 6 m/s in campus-follow). The default bounds are gross (10 m/s, 10 rad/s): KISS-ICP's
    single-frame steps are too noisy for a robot's own."""
    sim = Simulation(make_scenario("cluttered-3", seed=6))
    frames = [sim.frame(i)[0] for i in range(19)]
    truth = [np.linalg.inv(frames[0].T_world_sensor) @ f.T_world_sensor for f in frames]
    ahead = 14
    speed = np.linalg.norm(truth[ahead][:3, 3] - truth[11][:3, 3]) / 0.1
    assert 3.0 < speed and np.linalg.norm(truth[ahead][:3, 3] - 2 * truth[11][:3, 3] + truth[10][:3, 3]) < 0.5
    poses = {}
    for bound in (3.0, 1000.0):
        over = {"max_speed_mps": bound, "max_turn_radps": 4.0 if bound == 3.0 else bound}
        odo = Odometry(load_config(None, {"odometry": {"mode": "kiss_icp", **over}}).odometry)
        est = []
        for i, f in enumerate(frames[:14]):
            points = frames[ahead].points if i == 12 else f.points
            est.append(odo.pose(Frame(points=points, stamp_ns=f.stamp_ns, index=f.index)))
        poses[bound] = (est, odo.failures)
    (est, failures), (free, free_failures) = poses[3.0], poses[1000.0]
    assert failures == 1 and free_failures == 0
    assert np.linalg.norm(est[12][:2, 3] - truth[12][:2, 3]) < 0.15  # extrapolated
    assert np.linalg.norm(free[12][:2, 3] - truth[ahead][:2, 3]) < 0.15  # without the bound: the jump taken


def test_odometry_holds_still_through_a_blinded_sensor_and_keeps_its_map():
    """Someone standing against the sensor blinds it for seconds (no point beyond its minimum range: demo seed 2
    for 2.3 s, while the robot, its target lost, stood still). The last motion was extrapolated on every blind
    frame, so the world frame turned on at the last turn rate (57° in 1.7 s), and registration restarted on an
    empty map from there, keeping the error. Now the extrapolated motion halves on every failed frame in a row,
    and a frame with too few points keeps the map, so the first frame with points is registered against it."""
    sim = Simulation(make_scenario("cluttered-3", seed=6))
    frames = [sim.frame(i)[0] for i in range(16)]
    truth = [np.linalg.inv(frames[0].T_world_sensor) @ f.T_world_sensor for f in frames]
    odo = Odometry(load_config(None, {"odometry": {"mode": "kiss_icp"}}).odometry)
    period, blind = frames[1].stamp_ns - frames[0].stamp_ns, 20

    def pose(points, stamp_ns, index):
        return odo.pose(Frame(points=points, stamp_ns=stamp_ns, index=index))

    before = [pose(f.points, f.stamp_ns, f.index) for f in frames[:10]]
    last = np.linalg.inv(before[-2]) @ before[-1]  # the last registered motion
    step, turn = np.linalg.norm(last[:2, 3]), np.degrees(_angle(last[:3, :3]))
    assert np.linalg.norm(truth[9][:2, 3] - truth[8][:2, 3]) > 0.05  # the robot was moving
    # blind for 2 s, while the robot stands (the world holds still with it: the frames after are those it would
    # have seen next)
    during = [pose(frames[9].points[:0], frames[9].stamp_ns + (k + 1) * period, 10 + k) for k in range(blind)]
    assert odo.failures == blind
    moved = np.linalg.norm(during[-1][:2, 3] - before[-1][:2, 3])
    turned = np.degrees(_angle(np.linalg.inv(before[-1])[:3, :3] @ during[-1][:3, :3]))
    assert moved < 2.2 * step, (moved, step)  # 1 + 1/2 + 1/4 + ... of the last step, not 20 of them
    assert turned < 2.2 * turn + 0.1, (turned, turn)
    after = [pose(f.points, f.stamp_ns + blind * period, f.index + blind) for f in frames[10:]]
    assert odo.failures == blind  # registered again, against the map kept
    odo = Odometry(load_config(None, {"odometry": {"mode": "kiss_icp"}}).odometry)  # never blinded
    plain = [pose(f.points, f.stamp_ns, f.index) for f in frames][10:]
    off = [np.linalg.norm(p[:2, 3] - q[:2, 3]) for p, q in zip(after, plain, strict=True)]
    assert max(off) < 0.25 and off[-1] < 0.05, np.round(off, 3)  # it set off again: a transient, and caught up


def test_odometry_in_its_own_process_predicts_and_survives_its_death():
    sim = Simulation(make_scenario("standing", seed=4))
    odo = Odometry(load_config(None, {"odometry": {"mode": "kiss_icp", "background": True}}).odometry)
    reg = odo._reg
    try:
        first, err = None, []
        for i in range(25):
            frame, _ = sim.frame(i)
            truth, frame.T_world_sensor = frame.T_world_sensor, None
            if i == 12:
                reg._proc.kill()  # KISS-ICP can abort its process
                reg._proc.join()
            pose = odo.pose(frame)  # predicted from the frames registered before this one
            reg.wait()
            first = truth if first is None else first
            err.append(np.linalg.norm(pose[:2, 3] - (np.linalg.inv(first) @ truth)[:2, 3]))
        assert reg.restarts == 1 and odo.failures >= 1 and reg._proc.is_alive()
        assert reg.skipped == 0  # each frame was registered before the next came
        assert max(err) < 0.4 and np.median(err) < 0.2, np.round(err, 2)
        # restarted from the pose predicted at the frame it was handed, not from the last registered one (that set
        # the world frame back by the motion since, 0.2 m here for the rest of the run)
        assert np.median(err[13:]) < 0.13, np.round(err, 2)
        # a process that cannot be started again: registration goes on in the frame loop
        reg._proc.kill()
        reg._proc.join()
        reg.READY_S = 0.0
        frame, _ = sim.frame(25)
        frame.T_world_sensor = None
        pose = odo.pose(frame)
        assert reg.inline is not None and reg.restarts == 2 and np.isfinite(pose).all()
    finally:
        odo.close()
    assert not reg._proc.is_alive()


def test_scaled_motion_is_the_rotation_vector_scaled():
    from scipy.spatial.transform import Rotation

    from lopf.odometry import scaled_motion

    rng = np.random.default_rng(0)
    for i in range(300):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = (rng.uniform(0, 1e-7), np.pi - rng.uniform(0, 2e-3), rng.uniform(0, np.pi))[i % 3]
        delta = np.eye(4)
        delta[:3, :3] = Rotation.from_rotvec(axis * angle).as_matrix()
        delta[:3, 3] = rng.normal(size=3)
        f = rng.uniform(-1, 2)
        want = np.eye(4)
        want[:3, :3] = Rotation.from_rotvec(Rotation.from_matrix(delta[:3, :3]).as_rotvec() * f).as_matrix()
        want[:3, 3] = delta[:3, 3] * f
        np.testing.assert_allclose(scaled_motion(delta, f), want, atol=1e-8)


def test_odometry_hand_over_can_wait_until_the_command_is_sent():
    """lopf live's order: the pose is predicted, the command goes out, then the frame goes to the odometry
    process; the poses are those of handing over at once."""
    sim = Simulation(make_scenario("standing", seed=4))
    cfg = load_config(None, {"odometry": {"mode": "kiss_icp", "background": True}}).odometry
    poses = {}
    for defer in (False, True):
        odo = Odometry(cfg)
        reg = odo._reg
        if defer:
            odo.defer_hand_over()
        try:
            poses[defer] = []
            for i in range(12):
                frame, _ = sim.frame(i)
                frame.T_world_sensor = None
                poses[defer].append(odo.pose(frame))
                if defer:
                    assert not reg._busy and reg._pending[0] is frame, "nothing handed over before hand_over()"
                    odo.hand_over()
                assert reg._busy and reg._pending is None
                reg.wait()
            assert reg.skipped == 0 and len(reg.registered) == 2
        finally:
            odo.close()
    np.testing.assert_allclose(np.array(poses[True]), np.array(poses[False]), atol=1e-9)


def scenario_frames(name: str, seed: int, n: int):
    """The first n frames of a scenario, the detector's ground of each, and the true poses relative to the first."""
    sim = Simulation(make_scenario(name, seed=seed))
    detector = Detector.from_config(load_config(None, {}), front_end_only=True)
    frames = [sim.frame(i)[0] for i in range(n)]
    grounds = [detector.segment(f.points).ground for f in frames]
    return frames, grounds, [np.linalg.inv(frames[0].T_world_sensor) @ f.T_world_sensor for f in frames]


def odometry_runs(frames, grounds, truth, variants: dict) -> tuple[dict, dict, dict]:
    """KISS-ICP over the frames (without their own poses) with each variant's odometry settings: the xy RMS error
    against the true poses, the failed frames and the poses, by variant. With `background` the registered pose of
    each frame is taken, not the prediction."""
    errors, failures, poses = {}, {}, {}
    for name, odometry in variants.items():
        odo = Odometry(load_config(None, {"odometry": {"mode": "kiss_icp", **odometry}}).odometry)
        try:
            est = []
            for f, g in zip(frames, grounds, strict=True):
                est.append(odo.pose(Frame(points=f.points, stamp_ns=f.stamp_ns, index=f.index), g))
                if odometry.get("background"):
                    odo._reg.wait()
                    est[-1] = odo._reg.registered[-1][1]  # the registered pose, not the prediction
            failures[name] = odo.failures
        finally:
            odo.close()
        poses[name] = np.array(est)
        err = [np.sum((e[:2, 3] - t[:2, 3]) ** 2) for e, t in zip(est, truth, strict=True)]
        errors[name] = float(np.sqrt(np.mean(err)))
    return errors, failures, poses


def test_odometry_error_script_reports_position_and_heading():
    """scripts/odometry_error.py: KISS-ICP's error against the simulator's poses at the stamps, in position and
    heading, for each set of points registered. `room-single` seed 4 turns at up to 1.5 rad/s in its first 2 s:
    KISS-ICP's pose is the sweep's end, so its heading is off by up to about a sweep's turn there (8.6°)."""
    import subprocess
    import sys

    script = [sys.executable, str(ROOT / "scripts" / "odometry_error.py")]
    args = ["--scenarios", "room-single", "--seeds", "4", "--frames", "20"]
    proc = subprocess.run([*script, *args, "--json"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    (row,) = json.loads(proc.stdout)
    assert row["scenario"] == "room-single" and row["seed"] == 4
    for name in ("all points", "no ground", "ground thinned to 1/50"):
        r = row[name]
        assert r["failures"] == 0 and r["rms_m"] < 0.1 and r["max_m"] < 0.2, (name, r)
        assert 0.0 <= r["heading_median_deg"] <= r["heading_max_deg"] < 12.0, (name, r)
    table = subprocess.run([*script, *args], capture_output=True, text=True, timeout=600).stdout
    assert "heading median / max (°)" in table and "| room-single | 4 | " in table


def test_a_sweep_is_deskewed_to_its_first_point():
    """deskew_to_start: points of a still scene, each measured in the sensor frame of its own time while the sensor
    turns and moves at a constant rate over the sweep, are moved into the frame of the sweep's first point."""
    from lopf.odometry import _rotation_exp, deskew_to_start

    rng = np.random.default_rng(3)
    world = rng.uniform(-20, 20, size=(500, 3))
    stamps = np.sort(rng.uniform(0, 1, size=500))
    w, t = np.array([0.01, -0.02, 0.15]), np.array([0.12, -0.03, 0.01])  # 8.6° and 0.12 m over the sweep
    seen = np.empty_like(world)
    for i, (p, s) in enumerate(zip(world, stamps, strict=True)):
        R = _rotation_exp(s * w)
        seen[i] = R.T @ (p - s * t)  # the point in the sensor frame at time s
    motion = np.eye(4)
    motion[:3, :3], motion[:3, 3] = _rotation_exp(w), t
    np.testing.assert_allclose(deskew_to_start(seen, stamps, motion), world, atol=1e-9)
    np.testing.assert_allclose(deskew_to_start(seen, np.zeros(500), motion), seen)  # all at the first point
    assert np.abs(seen - world).max() > 1.0  # the sweep was bent: something was tested


def test_odometry_gives_the_pose_at_the_sweeps_first_point_while_turning():
    """A frame's stamp is its first point's time. KISS-ICP deskews a sweep to its last point and registers it there,
    one sweep's motion on, with the motion of the frame before; lopf deskews it to its first point instead, with
    the mean motion of the last three frames (a single frame's is noisy), so the pose it gives is the sensor's at
    the stamp: in `room-single` seed 4 the robot turns by up to 8.6° a sweep in its first 4 s, and the heading
    stays within 3.5° of the simulator's (KISS-ICP's deskewing: 8.9° off, 4.3° in the median). The floor is not
    registered (odometry.ground: drop), so the sensor's tilt is held by the walls alone: 1.6° off in the median
    (0.5° with the floor), which moves a point 0.3 m above the ground plane by under 1 cm on it."""
    frames, grounds, truth = scenario_frames("room-single", 4, 40)
    turns = [np.degrees(_angle(a[:3, :3].T @ b[:3, :3])) for a, b in zip(truth[:-1], truth[1:], strict=True)]
    assert max(turns) > 6.0, "the robot did not turn: nothing was tested"
    odo = Odometry(load_config(None, {"odometry": {"mode": "kiss_icp"}}).odometry)
    est = [
        odo.pose(Frame(points=f.points, stamp_ns=f.stamp_ns, index=f.index), g)
        for f, g in zip(frames, grounds, strict=True)
    ]
    yaw = [np.arctan2(e[1, 0], e[0, 0]) - np.arctan2(t[1, 0], t[0, 0]) for e, t in zip(est, truth, strict=True)]
    heading = np.degrees(np.abs(np.angle(np.exp(1j * np.array(yaw)))))
    tilt = np.degrees([np.arccos(np.clip(e[:3, 2] @ t[:3, 2], -1, 1)) for e, t in zip(est, truth, strict=True)])
    xy = [np.linalg.norm(e[:2, 3] - t[:2, 3]) for e, t in zip(est, truth, strict=True)]
    assert odo.failures == 0
    assert heading.max() < 3.5 and np.median(heading) < 1.5, heading.round(2)
    assert tilt.max() < 4.0 and np.median(tilt) < 2.0, tilt.round(2)
    assert max(xy) < 0.08, np.round(xy, 3)


def test_odometry_leaves_the_ground_and_what_lies_past_it_out():
    """A spinning LiDAR's rings on the ground move with it, and registered they hold KISS-ICP's estimate back: on
    open ground outdoors (`campus-follow` seed 41, 80 frames, 12 m driven) registering them left it about 3 m behind
    the simulator's poses. By default (odometry.ground: drop) only what the detector does not call ground is
    registered, and only within 30 m (odometry.max_range_m): the detector tells the ground within its region of
    interest (32 m) only, and past it a VLP-16's -1° ring meets the open ground about 50 m out. The odometry
    process registers the same points as the frame loop."""
    frames, grounds, truth = scenario_frames("campus-follow", 41, 80)
    assert np.linalg.norm(truth[-1][:2, 3]) > 10.0, "the robot hardly drove: nothing was tested"
    variants = {
        "default": {},
        "background": {"background": True},
        "ground kept, to 60 m": {"ground": "keep", "max_range_m": 60.0},
        "to 60 m": {"max_range_m": 60.0},
    }
    errors, failures, poses = odometry_runs(frames, grounds, truth, variants)
    assert not any(failures.values()), failures
    cfg = LopfConfig()
    assert cfg.odometry.ground == "drop" and cfg.odometry.max_range_m <= cfg.roi.max_range_m
    assert errors["default"] < 0.2, errors
    assert errors["ground kept, to 60 m"] > 1.0 and errors["to 60 m"] > 2 * errors["default"], errors
    np.testing.assert_allclose(poses["background"], poses["default"], atol=1e-6)


def test_odometry_map_keeps_its_points_per_voxel():
    """odometry.max_points_per_voxel reaches KISS-ICP's map: with configs/outdoor.yaml's 5, no voxel of the map
    holds more than 5 points (with KISS-ICP's 20, voxels do), and the poses are as near the simulator's."""
    frames, grounds, truth = scenario_frames("campus-follow", 41, 15)
    most, rms = {}, {}
    for per_voxel in (None, 20):
        over = {} if per_voxel is None else {"odometry": {"max_points_per_voxel": per_voxel}}
        cfg = load_config(ROOT / "configs" / "outdoor.yaml", over).odometry
        odo = Odometry(cfg)
        est = [
            odo.pose(Frame(points=f.points, stamp_ns=f.stamp_ns, index=f.index), g)
            for f, g in zip(frames, grounds, strict=True)
        ]
        icp = odo._reg._icp
        assert icp.config.mapping.max_points_per_voxel == cfg.max_points_per_voxel and odo.failures == 0
        voxels = np.floor(icp.local_map.point_cloud() / cfg.voxel_size_m).astype(np.int64)
        most[cfg.max_points_per_voxel] = int(np.unique(voxels, axis=0, return_counts=True)[1].max())
        err = [np.sum((e[:2, 3] - t[:2, 3]) ** 2) for e, t in zip(est, truth, strict=True)]
        rms[cfg.max_points_per_voxel] = float(np.sqrt(np.mean(err)))
    assert most[5] <= 5 < most[20] <= 20, most
    assert rms[5] < rms[20] + 0.05, rms


def test_odometry_leaves_the_people_out_of_its_map():
    """odometry.drop_people: the points of the people the detector finds do not reach KISS-ICP's map (they move);
    without it, the map holds points on the person walking ahead of the robot."""
    sim = Simulation(make_scenario("campus-follow", seed=41))
    cfg = load_config(None, {"odometry": {"mode": "kiss_icp"}})
    detector = Detector.from_config(cfg)
    frames = [sim.frame(i)[0] for i in range(3)]
    found = [detector.detect(f.points) for f in frames]
    people = [person_points(d.clusters) for d in found]
    assert all(p is not None and p.sum() > 100 for p in people), "no person found: nothing to test"
    on_people = {}
    for drop in (True, False):
        odo = Odometry(cfg.odometry.model_copy(update={"drop_people": drop}))
        for f, d, p in zip(frames, found, people, strict=True):
            pose = odo.pose(Frame(points=f.points, stamp_ns=f.stamp_ns, index=f.index), d.ground, p)
        world = odo._reg._icp.local_map.point_cloud()
        # the map's points on the last frame's people: within their boxes, above the ground they stand on
        local = (world - pose[:3, 3]) @ pose[:3, :3]
        count = 0
        person = d.clusters.is_person
        for c, size in zip(d.clusters.centroid[person], d.clusters.boxes.size[person], strict=True):
            inside = np.linalg.norm(local[:, :2] - c[:2], axis=1) < 0.5 * size[:2].max() + 0.05
            count += int((inside & (local[:, 2] > c[2] - 0.3)).sum())
        on_people[drop] = count
    # (a stray point the outlier removal took off a person, not in their cluster, may stay)
    assert on_people[False] >= 20 and on_people[True] <= 0.1 * on_people[False], on_people


def test_a_sweep_bent_by_a_trot_is_levelled_part_by_part_by_its_ground():
    """Under a trot the sensor rolls and pitches by degrees within one sweep, so the ground of one sweep is no
    plane: its far rings bend by tens of centimetres. Each part of the sweep by time, turned level by the ground
    in it, puts the whole ground back on one plane; L takes the sweep's first part into the levelled frame. A sweep
    without per-point times, or without ground all round (a corridor, whose floor the sensor sees ahead and behind
    only: the walls take the low beams to the sides), is left as it is."""
    frames, grounds, _ = scenario_frames("vibration", 4001, 8)  # a trot: roll 2-4°, pitch 1.5-3° at 2-3 Hz

    def off_one_plane(xyz):  # RMS distance of points from their least-squares plane, beyond 8 m
        c = xyz.mean(axis=0)
        n = np.linalg.eigh(np.cov((xyz - c).T))[1][:, 0]
        far = np.hypot(xyz[:, 0], xyz[:, 1]) > 8.0
        return float(np.sqrt(np.mean(((xyz[far] - c) @ n) ** 2)))

    bent, flat = [], []
    for f, g in zip(frames, grounds, strict=True):
        near = g & (np.hypot(f.points["x"], f.points["y"]) < 20.0)
        xyz = np.stack([f.points[c] for c in "xyz"], 1).astype(np.float64)
        out, L = level_sweep(f.points, g)
        lev = np.stack([out[c] for c in "xyz"], 1).astype(np.float64)
        bent.append(off_one_plane(xyz[near]))
        flat.append(off_one_plane(lev[near]))
        first = f.points["t"] <= np.quantile(f.points["t"], 0.05)
        np.testing.assert_allclose(lev[first], xyz[first] @ L[:3, :3].T + L[:3, 3], atol=1e-4)
        np.testing.assert_array_equal(out["t"], f.points["t"])
        assert level_sweep(f.points[["x", "y", "z"]], g) is None  # no per-point times
    # (the ground itself is uneven: 0.06 m off its plane, levelled; 0.12 m bent)
    assert np.median(flat) < 0.7 * np.median(bent) and np.median(flat) < 0.09, (np.round(bent, 3), np.round(flat, 3))
    assert level_sweep(frames[0].points, np.zeros(len(frames[0].points), dtype=bool)) is None
    sim = Simulation(make_scenario("corridor-range", seed=3000))
    corridor = sim.frame(0)[0].points
    ground = Detector.from_config(load_config(None, {}), front_end_only=True).segment(corridor).ground
    assert ground.sum() > 500 and level_sweep(corridor, ground) is None


def test_odometry_follows_a_trotting_robot_levelled_by_the_ground():
    """A sweep is deskewed by a constant motion; a trot's roll and pitch change too fast for that, and registering
    the bent sweeps as they are goes astray (with KISS-ICP's deskewing, by the last frame's motion: failed frames,
    restarts, metres off in `vibration`; deskewed by the mean of three, 0.23 m RMS over these 4 s, registering the
    ground and all to 60 m). Levelled by their ground first (odometry.level), they register within 0.2 m of the
    simulator's poses (0.15 m so; 0.11 m with the defaults, the ground left out and 30 m at most), in the frame
    loop and in the odometry process alike."""
    frames, grounds, truth = scenario_frames("vibration", 4001, 40)
    variants = {
        "ground, bent": {"level": False, "ground": "keep", "max_range_m": 60.0},
        "ground, levelled": {"ground": "keep", "max_range_m": 60.0},
        "levelled": {},
        "levelled, background": {"background": True},
    }
    errors, failures, poses = odometry_runs(frames, grounds, truth, variants)
    assert failures["levelled"] == failures["ground, levelled"] == 0, failures
    assert errors["ground, levelled"] < 0.2 and errors["ground, levelled"] < 0.8 * errors["ground, bent"], errors
    assert errors["levelled"] < 0.2, errors
    np.testing.assert_allclose(poses["levelled, background"], poses["levelled"], atol=1e-6)
    # the levelled world's up is the ground's normal, and the sensor's tilt in it follows the trot
    first = np.linalg.inv(poses["levelled"][0])
    tilt = [_angle((first @ e)[:3, :3].T @ t[:3, :3]) for e, t in zip(poses["levelled"], truth, strict=True)]
    assert np.degrees(np.median(tilt)) < 1.5, np.degrees(tilt).round(2)


def result(stamp: int, status: TargetStatus, tid, pos, tracks=()) -> FrameResult:
    r = FrameResult(frame_index=stamp, stamp_ns=int(stamp * 1e8), n_points=0, timings_ms={})
    p = None if pos is None else np.array([*pos, 0.9])
    r.target = TargetState(status, tid, p, p)
    r.tracks = [Track(i, TrackState.CONFIRMED, np.array([*xy, 0.9]), np.zeros(2), np.eye(2)) for i, xy in tracks]
    return r


def truth(stamp: int, people) -> LabelFrame:
    boxes = [
        LabelBox(np.array([*xy, 0.9]), np.array([0.5, 0.5, 1.7]), 0.0, "person", id=pid, num_points=50, target=pid == 1)
        for pid, xy in people
    ]
    return LabelFrame(frame=stamp, objects=boxes, sensor_pose=np.eye(4))


def test_tracking_metrics_count_id_changes_swaps_and_recaptures():
    m = TrackingMetrics()
    A, B = (2.0, 0.0), (2.0, 2.0)
    for k in range(10):
        m.add(result(k, TargetStatus.TRACKING, 7, A, [(7, A), (8, B)]), truth(k, [(1, A), (2, B)]))
    m.add(result(10, TargetStatus.LOST, 7, None, [(8, B)]), truth(10, [(1, A), (2, B)]))
    m.add(result(11, TargetStatus.REACQUIRED, 7, B, [(8, B)]), truth(11, [(1, A), (2, B)]))  # wrong person
    m.add(result(12, TargetStatus.TRACKING, 9, A, [(9, A), (8, B)]), truth(12, [(1, A), (2, B)]))  # new id
    s = m.summary()
    assert s["frames"] == 13 and s["tt"] == pytest.approx(11 / 13)
    assert s["ids"] == 1 and s["swaps"] == 2 and s["recaptures"] == 1 and s["recaptures_wrong"] == 1
    # 26 person-frames; two misses while the target is not a confirmed track, one id switch (7 -> 9)
    assert s["MOTA"] == pytest.approx(1 - 3 / 26) and s["IDF1"] < 1
    assert s["target_error_rms_m"] == pytest.approx(0.0)


def test_frames_out_of_order_repeated_and_after_a_gap():
    sim = Simulation(make_scenario("standing", seed=4))
    frames = [sim.frame(i)[0] for i in range(8)]
    f = follower()
    for fr in frames[:5]:
        f.step(fr)
    before = f.tracker.output()
    r = f.step(frames[2])  # out of order
    assert [t.track_id for t in r.tracks] == [t.track_id for t in before]
    f.step(frames[4])  # repeated
    frames[5].stamp_ns += 3_000_000_000  # a 3 s gap
    f.step(frames[5])
    f.close()
    assert dict(f.issues) == {"frames out of time order": 1, "repeated frames": 1, "gaps over 1 s": 1}


def test_eval_tables_show_every_seed_when_there_are_several():
    """The goals hold run by run: a mean TT over seeds can hide one bad seed, so each seed gets its cell."""
    from lopf.eval.suite import aggregate, markdown

    base = {"ids": 0, "recaptures_correct": 1, "MOTA": 0.8, "IDF1": 0.7, "PPV": 0.9, "recall": 0.9, "ms_p50": 30.0}
    runs = [
        {"seed": 2001, "tt": 0.99, "swaps": 0, "recaptures_wrong": 0, **base},
        {"seed": 2002, "tt": 0.738, "swaps": 1, "recaptures_wrong": 3, **base, "ids": 2},
    ]
    agg = aggregate(runs)
    assert "seed" not in agg and agg["swaps"] == 1 and agg["ids"] == 2 and agg["tt"] == pytest.approx(0.864)
    text = markdown({"ours": {"cluttered-4": agg}}, [2001, 2002], {"ours": {"cluttered-4": runs}})
    assert "| cluttered-4 | 0.864 | 2 | 1 |" in text
    assert "| scenario | seed 2001 | seed 2002 |" in text
    assert "| cluttered-4 | 0.990 | 0.738, 1 swap, 2 id changes, 3 wrong recaptures |" in text


def test_a_run_that_fails_does_not_end_the_eval(tmp_path):
    """A configuration whose runs raise (here: a checkpoint file that is not one) is reported run by run, in
    eval.md, eval.json and on stderr, with a failing exit status; the other configuration's runs are all there."""
    (tmp_path / "broken.pt").write_bytes(b"not a checkpoint")
    (tmp_path / "broken.yaml").write_text(f"classifier:\n  checkpoint: {tmp_path / 'broken.pt'}\n")
    out = tmp_path / "out"
    proc = run_lopf(
        "eval",
        "truth-poses",
        tmp_path / "broken.yaml",
        "-s",
        "standing",
        "--seeds",
        "21",
        "-n",
        5,
        "--out",
        out,
        check=False,
    )
    assert proc.returncode == 1 and "standing seed 21 failed" in proc.stderr and "broken.pt" in proc.stderr
    folder = next(out.iterdir())
    runs = json.loads((folder / "eval.json").read_text())["runs"]
    assert runs["truth-poses"]["standing"][0]["frames"] == 5
    broken = next(by for name, by in runs.items() if name != "truth-poses")
    assert "broken.pt" in broken["standing"][0]["error"]
    text = (folder / "eval.md").read_text()
    assert "Runs that failed" in text and "- standing seed 21:" in text


def test_eval_gives_a_yaml_config_that_leaves_the_odometry_to_auto_kiss_icp(tmp_path):
    """The suite removes the simulator's poses, so `auto` would be a fixed sensor: a YAML file of overrides that
    says nothing of the odometry is evaluated with KISS-ICP, as `ours`; one that names a mode keeps it."""
    from lopf.eval.suite import resolve

    (tmp_path / "mine.yaml").write_text("tracking:\n  centre_offset_m: 0.08\n")
    (tmp_path / "fixed.yaml").write_text("odometry: none\n")
    mine = resolve(str(tmp_path / "mine.yaml"))
    assert mine.odometry.mode == "kiss_icp" and mine.tracking.centre_offset_m == 0.08
    assert resolve(str(tmp_path / "fixed.yaml")).odometry.mode == "none"


def test_eval_writes_the_comparison_tables(tmp_path):
    proc = run_lopf("eval", "truth-poses", "no-reid", "-s", "standing", "--seeds", "21", "-n", 25, "--out", tmp_path)
    folder = next(tmp_path.iterdir())
    text = (folder / "eval.md").read_text()
    assert "## truth-poses" in text and "## no-reid" in text and "| standing |" in text
    assert "configurations side by side" in text and text in proc.stdout
    runs = json.loads((folder / "eval.json").read_text())["runs"]["truth-poses"]["standing"]
    assert runs[0]["frames"] == 25 and 0 <= runs[0]["tt"] <= 1 and runs[0]["track_target_ms_p50"] > 0
    assert runs[0]["seed"] == 21 and "TT by seed" not in text  # one seed: no table by seed
    bad = run_lopf("eval", "nonsense", "--out", tmp_path, check=False)
    assert bad.returncode == 2 and "not a built-in configuration" in bad.stderr
    # the same runs in two processes at once give the same metrics (only the timings differ)
    par = tmp_path / "par"
    run_lopf("eval", "truth-poses", "no-reid", "-s", "standing", "--seeds", "21", "-n", 25, "--out", par, "-j", 2)
    both = json.loads((next(par.iterdir()) / "eval.json").read_text())["runs"]
    serial = json.loads((folder / "eval.json").read_text())["runs"]
    timing = ("ms_p50", "ms_p95", "track_target_ms_p50", "odometry_ms_p50", "reid_train_ms")
    for name in ("truth-poses", "no-reid"):
        a, b = serial[name]["standing"][0], both[name]["standing"][0]
        assert {k: v for k, v in a.items() if k not in timing} == {k: v for k, v in b.items() if k not in timing}


def test_run_writes_tracks_and_target_and_flags_labels_of_other_frames(tmp_path):
    """lopf run with labels whose stamps belong to other frames: those are not scored, and the run says so."""
    out = tmp_path / "sim"
    run_lopf("simulate", "crossing", "--seed", 5, "--frames", 12, "--out", out)
    lines = (out / "labels.jsonl").read_text().splitlines()
    shifted = []
    for k, line in enumerate(lines):
        rec = json.loads(line)
        if k >= 8:
            rec["stamp_ns"] += 400_000_000
        shifted.append(json.dumps(rec))
    (out / "labels.jsonl").write_text("\n".join(shifted) + "\n")
    proc = run_lopf("run", out, "--labels", out / "labels.jsonl", "--out", tmp_path / "res")
    assert "labels of another stamp (not scored)" in proc.stdout
    folder = next((tmp_path / "res").iterdir())
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["labels"]["frames_with_stamp_mismatch"] == 4 and metrics["labels"]["frames_labelled"] == 8
    assert metrics["tracking"]["frames"] == 8 and metrics["detection"]["frames"] == 8
    tracks = read_csv(folder / "tracks.csv")
    target = read_csv(folder / "target.csv")
    assert len(target) == 12 and {r["state"] for r in target} <= {"none", "tracking"}
    assert target[-1]["state"] == "tracking" and target[-1]["target_id"] != ""
    assert {r["track_id"] for r in tracks} >= {target[-1]["target_id"]}


def test_ukf_survives_a_covariance_made_indefinite_by_rounding():
    b = BatchUKF(CoordinatedTurn(1.0, 1.0), 0.1)
    x = np.array([[0.0, 0.0, 1.0, 0.3, 0.1]])
    P = np.eye(5)[None] * 1e-4
    P[0, 3, 4] = P[0, 4, 3] = 2e-4  # not positive definite
    s = b.sigmas(x, P)
    assert s.shape == (1, 11, 5) and np.isfinite(s).all()


def test_the_target_coming_back_facing_the_sensor_is_known_across_views():
    """reid.across_views: the target is followed walking away (its back: a backpack brightens the torso and
    deepens the body, and the field of view cuts the head close by), leaves for 7 s, and comes back walking
    toward the sensor, showing its front. The model of the back refuses the front; scored by the model without
    the cues that change between front and back, the target is taken back, under its id, and a stranger who
    walks in beside it at the same time is not."""
    from lopf.tracking.reid import VIEWS, view_of
    from lopf.tracking.target import TargetManager

    ways = [
        view_of(np.array([3.0, 1.0]), np.array(v), np.array([1.0, 1.0]), 0.3)
        for v in ((1, 0), (-1, 0), (0, 1), (0.1, 0))
    ]
    assert [VIEWS[w] for w in ways] == ["away", "toward", "across", "standing"]
    rng = np.random.default_rng(7)
    shape_of = {"target": rng.uniform(0, 0.05, N_SHAPE), "stranger": rng.uniform(0, 0.05, N_SHAPE)}
    shape_of["front"] = shape_of["target"] + 0.2 * (rng.uniform(0, 0.05, N_SHAPE) - shape_of["target"])  # in part
    # top, box height, width, depth, legs and torso intensity
    cues_of = {
        "back": (1.40, 1.40, 0.50, 0.38, 14.0, 35.0),
        "front": (1.56, 1.56, 0.50, 0.31, 14.0, 71.0),
        "stranger": (1.62, 1.62, 0.44, 0.30, 40.0, 60.0),
    }

    def seen(who: str, look: str, xy) -> Detection:
        top, h, w, depth, legs, torso = np.array(cues_of[look]) + rng.normal(0, [0.02, 0.02, 0.02, 0.02, 1.5, 1.5])
        return Detection(
            np.array([*xy, 0.8]),
            np.array([depth, w, h]),
            0.0,
            0.95,
            300,
            features=np.r_[300, np.hypot(*xy), shape_of[who] + rng.normal(0, 0.005, N_SHAPE)],
            top_m=top,
            intensity_profile=np.array([legs, torso]),
        )

    def run(across: bool) -> tuple[list, TargetManager]:
        cfg = load_config(
            None,
            {
                "target": {"select": "id", "id": 1},
                "reid": {"background": False, "activation_s": 0.0, "min_positive": 10, "across_views": across},
            },
        )
        reid = Reidentifier(cfg.reid)
        tm = TargetManager(cfg.target, reid)
        out = []
        try:
            for k in range(170):
                stamp, rows = int(k * 1e8), []
                if k < 60:  # walking away at 1 m/s
                    xy = np.array([2.0 + 0.1 * k, 0.0])
                    rows.append((1, xy, np.array([1.0, 0.0]), seen("target", "back", xy)))
                elif k >= 130:  # back, walking toward the sensor beside a stranger
                    xy = np.array([8.0 - 0.1 * (k - 130), 0.5])
                    rows.append((3, xy, np.array([-1.0, 0.0]), seen("front", "front", xy)))
                    xy2 = xy + [0.0, -1.6]
                    rows.append((4, xy2, np.array([-1.0, 0.0]), seen("stranger", "stranger", xy2)))
                confirmed = TrackState.CONFIRMED
                records = [TrackRecord(tid, confirmed, 0, stamp, stamp, detection=d) for tid, _, _, d in rows]
                tracks = [Track(tid, confirmed, np.array([*xy, 0.9]), v) for tid, xy, v, _ in rows]
                out.append(tm.step(stamp, records, tracks, np.eye(4)))
            assert reid.ready and reid.model.views == (frozenset({1}) if across else frozenset())  # walking away
        finally:
            reid.close()
        return out, tm

    states, tm = run(True)
    assert states[59].status == TargetStatus.TRACKING and states[100].status == TargetStatus.LOST
    assert tm.track_id == 3 and states[-1].target_id == 1 and tm.recaptures == 1
    first = next(k for k, s in enumerate(states) if k > 60 and s.status != TargetStatus.LOST)
    assert first <= 140, f"taken back only {(first - 130) / 10} s after coming back"
    states, tm = run(False)
    # the back's model alone scores the front below the threshold, and not far enough above the stranger
    assert tm.track_id != 3 and states[-1].status == TargetStatus.LOST
