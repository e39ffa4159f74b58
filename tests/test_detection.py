"""Detection stages on known geometry, real scans and simulated ones; the network; bad input."""

from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import shared
from lopf.config import LopfConfig, load_config
from lopf.detection.classifier import Classifier
from lopf.detection.clustering import Boxes, dp_means, euclidean_clusters
from lopf.detection.detector import Detector
from lopf.detection.fastnet import FastLoPFNet
from lopf.detection.features import FeatureSpec, compute_features
from lopf.detection.ground import GroundPlane
from lopf.detection.model import LoPFNet
from lopf.detection.neighbours import ScanNeighbourhood, TreeNeighbourhood
from lopf.detection.outliers import OutlierFilter
from lopf.errors import ConfigError
from lopf.io import open_source
from lopf.points import make_points
from lopf.sim.props import CLASS_CODE
from lopf.sim.scenario import PersonSpec, RobotSpec, ScenarioSpec
from lopf.sim.simulator import Simulation
from lopf.sim.suite import make_scenario

RNG = np.random.default_rng(0)


def sim_frame(name="cluttered-3", seed=1, i=3):
    return Simulation(make_scenario(name, seed=seed, frames=i + 1)).frame(i)


def test_ground_plane_with_a_prior():
    g = GroundPlane()
    xy = RNG.uniform(-10, 10, (5000, 2))
    slope = np.tan(np.radians(5))
    ground = np.c_[xy, -0.9 + slope * xy[:, 0] + RNG.normal(0, 0.01, len(xy))]
    bxy = RNG.uniform(2, 3, (500, 2))
    box = np.c_[bxy, -0.9 + slope * bxy[:, 0] + RNG.uniform(0.1, 1.4, 500)]
    h = g.fit(np.vstack([ground, box]))
    n, d = g.plane
    assert np.degrees(np.arccos(n[2])) == pytest.approx(5, abs=0.5)
    assert np.abs(h[:5000]).max() < 0.06 and (h[5000:] > 0.05).mean() > 0.95
    # a frame without ground of its own keeps last frame's plane (or one close to it)
    h2 = g.fit(box[box[:, 2] > -0.5])
    assert h2 is not None and np.degrees(np.arccos(g.plane[0] @ n)) < 5
    # a wall is not a ground plane
    fresh = GroundPlane()
    wall = np.c_[RNG.uniform(1, 5, 3000), np.full(3000, 2.0), RNG.uniform(-2, -0.4, 3000)]
    assert fresh.fit(wall) is None


def test_a_reset_detector_repeats_a_fresh_one():
    """`reset` starts a new recording: its frames give what a new detector gives, whatever came before (the
    ground's random hypotheses start over too)."""
    frames = [sim_frame("cluttered-3", 1, i)[0].points for i in (0, 3)]
    used = Detector.from_config(LopfConfig())
    for p in frames:
        used.detect(p)
    used.reset()
    fresh = Detector.from_config(LopfConfig())
    for p in frames:
        a, b = used.detect(p), fresh.detect(p)
        np.testing.assert_array_equal(a.ground, b.ground)
        np.testing.assert_array_equal(a.clusters.labels, b.clusters.labels)
        np.testing.assert_array_equal(a.clusters.score, b.clusters.score)


@pytest.mark.parametrize(
    "name,seed",
    [("room-single", 1), ("room-single", 2), ("corridor-range", 2), ("leave-reenter", 1), ("cluttered-3", 1)],
)
def test_ground_plane_is_the_floor_where_walls_take_most_beams(name, seed):
    """In a room or a corridor the floor is 5-20% of what lies below the sensor; the walls' lower rings and the
    tops of boxes offered planes tilted 1-6° that held more points (floor 0.06-0.45 m off). The fitted plane must
    be the floor, and nearly nothing may lie under it."""
    frame, _ = sim_frame(name, seed=seed, i=0)
    pts = frame.points
    xyz = np.stack([pts["x"], pts["y"], pts["z"]], 1).astype(np.float64)
    g = GroundPlane()
    h = g.fit(xyz)
    floor = pts["class"] == CLASS_CODE["ground"]
    assert np.median(np.abs(h[floor])) < 0.02
    assert np.degrees(np.arccos(g.plane[0][2])) < 1.5
    assert (h < -0.25).mean() < 0.001


def test_outlier_filter_keeps_surfaces_and_far_people():
    sim, _ = sim_frame("corridor-range", seed=2, i=150)  # the person is far down the corridor
    pts = sim.points
    xyz = np.stack([pts["x"], pts["y"], pts["z"]], 1).astype(np.float64)
    scatter = RNG.uniform(-8, 8, (60, 3))  # lone points in the air
    xyz2 = np.vstack([xyz, scatter])
    ring = np.concatenate([pts["ring"], RNG.integers(0, 16, 60)]).astype(np.uint16)
    nb = ScanNeighbourhood(xyz2, ring)
    keep = OutlierFilter().inliers(xyz2, nb)
    assert keep[: len(xyz)].mean() > 0.9
    person = pts["instance"] == 1
    assert person.sum() > 10 and keep[: len(xyz)][person].mean() > 0.8
    assert keep[len(xyz) :].mean() < 0.3


def test_people_beyond_the_outlier_range_keep_every_point():
    """Down a corridor, a person 16-18 m away has 13-18 points on two or three rings: the statistic would take a
    third to a half of them (too few left for a cluster at 18 m); beyond `outliers.max_range_m` all are kept and
    one cluster holds them. Lone points in the air out there make no cluster."""
    for i, n_min in ((150, 15), (170, 13)):
        frame, _ = sim_frame("corridor-range", seed=2, i=i)
        pts = frame.points
        person = pts["instance"] == 1
        xyz = np.stack([pts["x"], pts["y"], pts["z"]], 1).astype(np.float64)
        assert 15 < np.hypot(*xyz[person, :2].mean(0)) < 19 and person.sum() >= n_min
        nb = ScanNeighbourhood(xyz, pts["ring"])
        assert OutlierFilter().inliers(xyz, nb)[person].all()
        assert OutlierFilter(max_range_m=0).inliers(xyz, nb)[person].mean() < 0.65
        largest = {}
        for max_range in (10.0, 0.0):
            cfg = LopfConfig(outliers={"max_range_m": max_range})
            seg = Detector.from_config(cfg, front_end_only=True).segment(pts)
            lab = seg.frame_labels()[person]
            largest[max_range] = np.bincount(lab[lab >= 0]).max() if (lab >= 0).any() else 0
        assert largest[10.0] >= n_min and largest[0.0] < largest[10.0]
    # lone points 12-20 m away, kept by the filter, form no cluster
    az = RNG.uniform(-np.pi, np.pi, 40)
    r = RNG.uniform(12, 20, 40)
    lone = np.zeros(40, dtype=pts.dtype)
    lone["x"], lone["y"], lone["z"] = r * np.cos(az), r * np.sin(az), RNG.uniform(-0.5, 1.0, 40)
    lone["ring"] = RNG.integers(0, 16, 40)
    seg = Detector.from_config(LopfConfig(), front_end_only=True).segment(np.concatenate([pts, lone]))
    assert (seg.frame_labels()[len(pts) :] < 0).all()


def test_scan_columns_are_atan2s_even_at_column_edges():
    """The scan's azimuth columns (a polynomial, atan2 near a column's edge) are those of float32 atan2, on points
    placed on the edges of every column and just either side, for the column counts of real sensors."""
    from lopf.detection.kernels import azimuth_columns

    for cols in (1800, 1808, 2083, 4096):
        edge = np.repeat(np.arange(cols), 7) + np.tile([0, 1e-12, -1e-12, 1e-7, -1e-7, 1e-5, 0.5], cols)
        az = np.r_[edge * 2 * np.pi / cols, RNG.uniform(-np.pi, np.pi, 20_000)]
        r = RNG.uniform(0.5, 120, len(az))
        xyz = np.stack([r * np.cos(az), r * np.sin(az), np.zeros_like(az)], 1)
        xyz = np.vstack([xyz, [[0, 0, 1], [-1, 0, 0], [-1, -0.0, 0], [1, -0.0, 0], [-1, -1e-300, 0]]])
        want = np.arctan2(xyz[:, 1], xyz[:, 0]).astype(np.float32)
        want[want < 0] += np.float32(2 * np.pi)
        want = np.minimum((want * np.float32(cols / (2 * np.pi))).astype(np.int64), cols - 1)
        assert np.array_equal(azimuth_columns(xyz, cols), want)


@pytest.mark.parametrize("m", [1, 2, 3, 5])
def test_mean_distance_to_the_nearest_candidates(m):
    """The compiled mean distance of each point to its m nearest candidates, each link seen from both ends,
    against the same from the candidate lists in numpy (a real VLP-16 frame)."""
    pts = list(open_source(shared("veloview-testing-pcap/vlp-16-test-90deg-1-50-frames.pcap")))[10].points
    xyz, ring = non_ground(pts)
    nb = ScanNeighbourhood(xyz, ring)
    cand, dist = nb._candidates()
    links = [[] for _ in range(len(cand))]
    for i, k in zip(*np.nonzero(cand >= 0), strict=True):
        links[i].append(dist[i, k])
        links[cand[i, k]].append(dist[i, k])
    cell = np.array([np.mean(np.sort(d)[:m], dtype=np.float64) if d else np.inf for d in links])
    own = ~nb.shared
    assert np.array_equal(nb.mean_nn_distance(m)[own], cell[nb.cell_of_point[own]])


def exact_euclidean(xyz, tol):
    """Euclidean cluster extraction as open3d does it (DBSCAN with min_points = 1)."""
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    return np.asarray(pc.cluster_dbscan(eps=tol, min_points=1))


def cluster_agreement(ours: np.ndarray, theirs: np.ndarray, lo: int = 10, hi: int = 4096, only=None) -> float:
    """Share of the reference's clusters of a size the detector keeps (lo-hi points) that we reproduce: one of
    ours overlaps it with an intersection over union of at least 0.9. `only`: of each point, whether it counts;
    then only clusters of mostly such points are compared (a person's, say)."""
    return float(np.mean(agreements(ours, theirs, lo, hi, only)))


def agreements(ours: np.ndarray, theirs: np.ndarray, lo: int = 10, hi: int = 4096, only=None) -> list[bool]:
    good = []
    for c in np.unique(theirs):
        m = theirs == c
        if not lo <= m.sum() <= hi or (only is not None and np.mean(only[m]) <= 0.5):
            continue
        counts = np.bincount(ours[m][ours[m] >= 0]) if (ours[m] >= 0).any() else np.zeros(1)
        best = int(np.argmax(counts))
        inter = counts[best]
        good.append(inter / (m.sum() + (ours == best).sum() - inter) >= 0.9)
    return good


def non_ground(frame_points, with_mask=False):
    xyz = np.stack([frame_points["x"], frame_points["y"], frame_points["z"]], 1).astype(np.float64)
    g = GroundPlane()
    h = g.fit(xyz)
    keep = ~g.is_ground(xyz, h) & (h < 2.4) & (np.linalg.norm(xyz, axis=1) < 25)
    return (xyz[keep], frame_points["ring"][keep]) + ((keep,) if with_mask else ())


@pytest.mark.parametrize("where, at_least", [("sim", 0.85), ("real-pcap", 0.95), ("real-pcd-dual-return", 0.75)])
def test_scan_order_clusters_agree_with_open3d_euclidean_clustering(where, at_least):
    """Our O(N) clusters against open3d's Euclidean clustering (DBSCAN, min_points 1) with the same tolerance:
    the person-sized ones are the same, on simulated and real VLP-16 frames. Dual returns (nebula's decoder
    interleaves the two) agree less: a stray second return can break a ring's chain. In simulation the people's
    clusters are compared, over twenty frames (51 of 56 agree); of all person-sized clusters (furniture too),
    72-100% do frame by frame."""
    if where == "sim":
        good = []
        for seed in range(4):
            for i in (3, 10, 20, 30, 40):
                pts = sim_frame("cluttered-3", seed, i)[0].points
                xyz, ring, keep = non_ground(pts, with_mask=True)
                person = pts["class"][keep] == CLASS_CODE["person"]
                ours = euclidean_clusters(xyz, ScanNeighbourhood(xyz, ring), 0.25)
                good += agreements(ours, exact_euclidean(xyz, 0.25), only=person)
        assert len(good) >= 40 and np.mean(good) >= at_least
        return
    elif where == "real-pcd-dual-return":
        pts = next(iter(open_source(sorted(shared("nebula-vlp16-ros2bag/vlp16_pcd").glob("*.pcd"))[0])))
        pts = pts.points
    else:
        pts = list(open_source(shared("veloview-testing-pcap/vlp-16-test-90deg-1-50-frames.pcap")))[10].points
    xyz, ring = non_ground(pts)
    tol = 0.25
    ours = euclidean_clusters(xyz, ScanNeighbourhood(xyz, ring), tol)
    theirs = exact_euclidean(xyz, tol)
    assert cluster_agreement(ours, theirs) >= at_least


def test_tree_neighbourhood_for_clouds_without_rings():
    """Its voxel grid approximates the Euclidean criterion: the people's clusters agree with open3d's."""
    good = []
    for seed in range(4):
        for i in (3, 10):
            pts = sim_frame("cluttered-3", seed, i)[0].points
            xyz, _, keep = non_ground(pts, with_mask=True)
            ours = euclidean_clusters(xyz, TreeNeighbourhood(xyz), 0.25)
            good += agreements(ours, exact_euclidean(xyz, 0.25), only=pts["class"][keep] == CLASS_CODE["person"])
    assert len(good) >= 20 and np.mean(good) >= 0.95


def test_dp_means_splits_two_people_side_by_side():
    a, r = RNG.uniform(0, 2 * np.pi, 400), np.sqrt(RNG.uniform(0, 1, 400))
    one = np.c_[0.15 * r * np.cos(a), 0.27 * r * np.sin(a)]  # a body seen from above: 0.3 m deep, 0.54 m wide
    assert len(np.unique(dp_means(one, 0.45))) == 1
    two = np.vstack([one, one + [0.0, 0.7]])
    parts = dp_means(two, 0.45)
    assert len(np.unique(parts)) == 2
    assert np.unique(parts[:400]).size == 1 and np.unique(parts[400:]).size == 1 and parts[0] != parts[-1]


def test_the_detectors_splits_are_dp_means_cluster_by_cluster():
    """The compiled pass that splits a frame's wide clusters gives what dp_means gives each of them, with its
    centres from above the hips where the whole body is in view (simulated people side by side and a crowd)."""
    from lopf.detection.clustering import Clusterer, cluster_boxes

    clusterer, seen = Clusterer(), 0
    for name in ("side-by-side", "crowd"):
        xyz, ring = non_ground(sim_frame(name, seed=3, i=10)[0].points)
        lab = euclidean_clusters(xyz, ScanNeighbourhood(xyz, ring), 0.25)
        lab[np.isin(lab, np.flatnonzero(np.bincount(lab[lab >= 0]) < 10))] = -1
        keep = lab >= 0
        p, lab = xyz[keep], np.unique(lab[keep], return_inverse=True)[1]
        k = int(lab.max()) + 1
        boxes = cluster_boxes(p, lab, k)
        got, got_k = clusterer._split(p, lab, boxes, k)
        want, want_k = lab.copy(), k
        width = np.maximum(boxes.size[:, 0], boxes.size[:, 1])
        for c in np.flatnonzero((width >= 0.7) & (width <= 2 * 1.2 + 0.45) & (boxes.size[:, 2] >= 0.3)):
            idx = np.flatnonzero(lab == c)
            z = p[idx, 2]
            fit = z >= z.max() - 0.45 * np.ptp(z) if np.ptp(z) >= Clusterer.WHOLE_BODY_M else None
            parts = dp_means(p[idx, :2], 0.45, fit)
            for part in range(1, int(parts.max()) + 1):
                want[idx[parts == part]] = want_k
                want_k += 1
            seen += 1
        assert got_k == want_k and np.array_equal(got, want)
    assert seen >= 2


def _owners_of_a_pair(det, apart_m: float) -> set[int]:
    """The people (ids 1 and 2, standing 2 m ahead, `apart_m` between their centres) who own most of the points of
    some cluster."""
    half = apart_m / 2
    people = [PersonSpec(id=k + 1, path=[(2.0, half * (1 if k else -1))], pauses=[0.0], build=1.0) for k in range(2)]
    spec = ScenarioSpec(name="pair", frames=1, extent=(-10, 10, -10, 10), people=people, robot=RobotSpec(), target_id=1)
    frame, _ = Simulation(spec).frame(0)
    seg = det.segment(frame.points)
    inst = frame.points["instance"][seg.index]
    return {int(np.bincount(inst[seg.labels == c]).argmax()) for c in range(len(seg.boxes.yaw))}


def test_two_people_side_by_side_become_two_clusters():
    assert {1, 2} <= _owners_of_a_pair(Detector(None), 0.7)


def _cut_and_shared(det, scenario: str, seeds, upto: int | None = 300) -> tuple[int, int, int]:
    """(people in view with 100 points or more, those cut into more than one cluster, clusters whose points are
    two people's: the second holds 30% as many as the first) over every tenth frame of a scenario (up to `upto`)."""
    seen = cut = mixed = 0
    for seed in seeds:
        sim = Simulation(make_scenario(scenario, seed=seed))
        for i in range(5, min(sim.spec.frames, upto or sim.spec.frames), 10):
            frame, rec = sim.frame(i)
            people = [o["id"] for o in rec["objects"] if o["class"] == "person"]
            seg = det.segment(frame.points)
            inst = frame.points["instance"][seg.index]
            owned: dict[int, int] = {}
            for c in range(len(seg.boxes.yaw)):
                ids, n = np.unique(inst[seg.labels == c], return_counts=True)
                own = int(ids[np.argmax(n)])
                owned[own] = owned.get(own, 0) + 1
                mixed += int(own in people and np.sum(np.isin(ids, people) & (ids != own) & (n > 0.3 * n.max())))
            for p in people:
                if (frame.points["instance"] == p).sum() >= 100:
                    seen += 1
                    cut += owned.get(p, 0) > 1
    return seen, cut, mixed


def test_a_person_walking_beside_another_is_one_cluster():
    """dp-means on a pair walking side by side: the farthest points open a centre in each half of one person,
    and that person came out as two clusters 0.3 m apart, each with a track of its own. Centres closer than
    dpmeans_merge_m are one person: over side-by-side seeds 0-5 (every tenth frame), people cut in two fall
    from 7% of the views (25 of 359) to 1% (4), and two people share a cluster no more often."""
    counts = {}
    for merge in (0.38, 0.0):
        over = {"clustering": {"dpmeans_merge_m": merge, "join_m": 0.0}}  # dp-means alone
        det = Detector.from_config(load_config(None, over), front_end_only=True)
        counts[merge] = _cut_and_shared(det, "side-by-side", range(6), upto=None)
    (seen, cut, shared), (_, cut_before, shared_before) = counts[0.38], counts[0.0]
    assert cut <= 0.025 * seen and cut_before >= 3 * max(cut, 1), counts
    assert shared <= shared_before, counts


def test_pieces_of_one_body_are_joined():
    """Clusters whose centres stand closer than join_m (0.38 m; off by default) on the ground are one body: legs
    below a torso that a gap between beams cut apart, or two pieces side by side that a split left (a passer-by
    close to the sensor came out as two people 0.15 m apart). In crowds and cluttered rooms people cut in two
    become rarer, two people share a cluster no more often, and two people shoulder to shoulder stay two."""
    counts = {}
    for join in (0.38, 0.0):
        det = Detector.from_config(load_config(None, {"clustering": {"join_m": join}}), front_end_only=True)
        counts[join] = [_cut_and_shared(det, s, (0, 1)) for s in ("crowd", "cluttered-4")]
    for (_, cut, mixed), (_, cut_before, mixed_before) in zip(counts[0.38], counts[0.0], strict=True):
        assert cut < cut_before and mixed <= mixed_before, counts
    # shoulder to shoulder, 0.5 m between their centres
    det = Detector.from_config(load_config(None, {"clustering": {"join_m": 0.38}}), front_end_only=True)
    assert {1, 2} <= _owners_of_a_pair(det, 0.5)


def test_size_filters_drop_walls_and_keep_people():
    """The person is clustered: in nine frames the kept clusters hold most of the target's points (an arm that
    swings clear of the body at 1.7 m can fall apart from it: 0.77-0.98 of them, median 0.95)."""
    shares = []
    for seed in (3, 4, 5):
        for i in (5, 15, 25):
            frame, label = sim_frame("room-single", seed=seed, i=i)
            seg = Detector(None).segment(frame.points)
            assert seg.boxes.size[:, :2].max() <= 1.2 + 1e-6 and seg.boxes.size[:, 2].max() <= 2.3 + 1e-6
            inst = frame.points["instance"][seg.index]
            kept = seg.labels >= 0
            shares.append((inst[kept] == 1).sum() / (frame.points["instance"] == 1).sum())
            assert not np.any(
                np.isin(inst[kept], [o["id"] for o in label["objects"] if o["class"] == "wall"])
                & (np.bincount(seg.labels[kept]).max() > 4096)
            )
    assert min(shares) > 0.7 and np.median(shares) > 0.9, shares


def test_a_person_beside_a_wall_is_clustered_apart_from_it():
    """`crowd` seed 9003, frame 188: the target stands 1 m from the sensor beside a wall. At the full tolerance their
    points join the wall's in one cluster of 11,099 points, dropped whole (over twice clustering.max_points), and the
    target's track starved in every other frame. With clustering.retry_factor (an option: a wall's pieces cost
    precision indoors) such a cluster is clustered again at that share of the tolerances, and the target comes out as
    a cluster of their own. Such pieces are no person detections on their own (a wall's door frames would be too):
    they are marked `retried`, for the tracker to continue tracks with."""
    frame, rec = sim_frame("crowd", seed=9003, i=188)
    target = next(o["id"] for o in rec["objects"] if o["target"])
    kept = {}
    for factor in (0.6, 0.0):
        cfg = LopfConfig(clustering={"retry_factor": factor})
        seg = Detector.from_config(cfg, front_end_only=True).segment(frame.points)
        inst = frame.points["instance"][seg.index]
        labels = seg.labels[inst == target]
        kept[factor] = (labels >= 0).mean()
        if factor:
            main = np.bincount(labels[labels >= 0]).argmax()
            assert (labels == main).mean() > 0.99 and (inst[seg.labels == main] == target).all()
            assert seg.boxes.size[:, :2].max() <= 1.2 + 1e-6
    assert kept[0.6] > 0.99 and kept[0.0] == 0.0, kept
    out = Detector.from_config(LopfConfig(clustering={"retry_factor": 0.6})).detect(frame.points)
    c = np.bincount(out.clusters.labels[(frame.points["instance"] == target) & (out.clusters.labels >= 0)]).argmax()
    assert out.clusters.retried[c] and out.clusters.score[c] > 0.5 and not out.clusters.is_person[c]
    assert not (out.clusters.retried & out.clusters.is_person).any()


def test_clusters_taller_than_people_are_dropped():
    """Trees, poles and walls that the region of interest cuts at 2.4 m reach higher above the ground than any
    person (clustering.max_top_m, 2.2 m): outdoors such clusters are dropped, and every person seen is kept."""
    person = CLASS_CODE["person"]
    tall, people = 0, 0
    for seed in (3, 4):
        for i in (5, 25):
            frame, _ = sim_frame("campus-follow", seed=seed, i=i)
            for max_top in (2.2, 10.0):
                cfg = LopfConfig(clustering={"max_top_m": max_top})
                seg = Detector.from_config(cfg, front_end_only=True).segment(frame.points)
                kept = seg.labels >= 0
                k = int(seg.labels.max()) + 1 if kept.any() else 0
                top = np.full(k, -np.inf)
                np.maximum.at(top, seg.labels[kept], seg.height[kept])
                cls = frame.points["class"][seg.index][kept]
                share = np.bincount(seg.labels[kept], weights=cls == person, minlength=k) / np.bincount(
                    seg.labels[kept], minlength=k
                )
                if max_top == 2.2:
                    assert top.max() <= 2.2 + 1e-9
                    people += int((share > 0.5).sum())
                    with_rule = (share > 0.5).sum()
                else:
                    assert (share[top > 2.2] <= 0.5).all()  # what the rule drops holds no person
                    assert (share > 0.5).sum() == with_rule
                    tall += int((top > 2.2).sum())
    assert tall >= 4 and people >= 4, (tall, people)


def test_a_cluster_too_short_for_a_person_at_its_range_is_none():
    """What a VLP-16 0.9 m above the floor shows of a person 1.5 m tall: 0.50 m at 1 m (its beams reach 0.27 m up
    and down; less a 2 degree gap), 1.30 m at 3 m, 1.08 m at 12 m (the head and the feet fall between beams 0.42 m
    apart). A cluster shorter than 0.4 of that is no person; without a ground plane nothing is short."""
    det = Detector.from_config(LopfConfig(), front_end_only=True)
    at = np.array([[1.0, 0.0, 0.0], [0.0, 3.0, 0.0], [-3.0, 0.0, 0.0], [12.0, 0.0, 0.0], [12.0, 0.0, 0.0]])
    tall = np.array([0.25, 0.45, 1.2, 0.5, 0.38])  # a torso's slice; a box; a person; a far person; a far box
    boxes = Boxes(at, np.c_[np.full(5, 0.5), np.full(5, 0.3), tall], np.zeros(5))
    assert not det.too_short(boxes).any()  # no plane yet
    det.ground.plane = (np.array([0.0, 0.0, 1.0]), 0.9)
    assert det.too_short(boxes).tolist() == [False, True, False, False, True]
    det.min_visible = 0.0
    assert not det.too_short(boxes).any()


def test_clusters_too_short_for_people_are_no_person_detections():
    """In furnished rooms (fresh seeds) the rule takes boxes and chair backs the network calls people off the person
    detections, and no person: the clusters and their scores are the same, only `is_person` changes."""
    off = Detector.from_config(LopfConfig(classifier={"min_visible_fraction": 0.0}))
    on = Detector.from_config(LopfConfig())
    people = dropped_people = dropped_things = 0
    for name in ("cluttered-3", "cluttered-4"):
        sim = Simulation(make_scenario(name, seed=322, frames=200))
        for i in range(0, 200, 10):
            frame, rec = sim.frame(i)
            a, b = on.detect(frame.points).clusters, off.detect(frame.points).clusters
            assert np.array_equal(a.labels, b.labels) and np.array_equal(a.score, b.score)
            assert not (a.is_person & ~b.is_person).any()
            ids = [o["id"] for o in rec["objects"] if o["class"] == "person"]
            lab = b.labels[b.labels >= 0]
            inst = frame.points["instance"][b.labels >= 0]
            share = np.bincount(lab, weights=np.isin(inst, ids), minlength=len(b)) / np.bincount(lab, minlength=len(b))
            gone = b.is_person & ~a.is_person
            people += int((b.is_person & (share > 0.5)).sum())
            dropped_people += int((gone & (share > 0.5)).sum())
            dropped_things += int((gone & (share <= 0.5)).sum())
    assert people > 100 and dropped_people == 0 and dropped_things >= 5, (people, dropped_people, dropped_things)


def test_features_as_the_paper_defines_them():
    # a standing 'person': a vertical cylinder 1.7 m tall, 0.5 m wide, 0.3 m deep, 4 m ahead
    n = 600
    a = RNG.uniform(0, 2 * np.pi, n)
    xyz = np.c_[4 + 0.15 * np.cos(a), 0.25 * np.sin(a), RNG.uniform(-0.9, 0.8, n)]
    f = compute_features(xyz, np.zeros(n, dtype=np.int64), 1)
    assert f.f1[0] == n and f.f2[0] == pytest.approx(np.linalg.norm(xyz, axis=1).min())
    assert f.f3.shape == (1, 14, 7) and f.f4.shape == (1, 9, 5) and f.f5.shape == (1, 8, 8, 4)
    for h in (f.f3, f.f4, f.f5):
        assert h.sum() == pytest.approx(1.0)
    # e1 is vertical: the 14 bins of f3 along e1 cover the height evenly
    assert np.allclose(f.f3[0].sum(axis=1), 1 / 14, atol=0.03)
    # f5 by eq. (1)-(2): with the +1 in the denominator a 0.3 × 0.5 × 1.7 m box fills only the low voxels
    occupied = np.argwhere(f.f5[0] > 0)
    assert occupied[:, 0].max() <= int(8 * 0.3 / 1.3) and occupied[:, 2].max() == int(4 * 1.7 / 2.7)
    # vectorised over clusters: two clusters at once equal one at a time
    xyz2 = np.vstack([xyz, xyz[:300] + [0, 3, 0]])
    labels = np.r_[np.zeros(n), np.ones(300)].astype(np.int64)
    both = compute_features(xyz2, labels, 2)
    alone = compute_features(xyz[:300] + [0, 3, 0], np.zeros(300, dtype=np.int64), 1)
    assert np.allclose(both.f3[1], alone.f3[0]) and np.allclose(both.f5[1], alone.f5[0])


def test_network_is_the_papers_and_fast_inference_matches_it():
    net = LoPFNet()
    assert sum(p.numel() for p in net.parameters()) == 262_599
    for grid in ((8, 8, 16), (8, 8, 8), (8, 8, 4), (4, 4, 8), (4, 4, 4)):
        torch.manual_seed(1)
        m = LoPFNet(grid=grid).eval()
        x2, x3 = torch.randn(20, 145), torch.rand(20, 1, *grid)
        sparse = x3 * (torch.rand(x3.shape) < 0.1)  # mostly empty, as an occupancy grid is
        fast = FastLoPFNet(m)
        for x in (x3, sparse):
            with torch.inference_mode():
                ref = m(x2, x).numpy()
            assert np.abs(fast.logits(x2.numpy(), x[:, 0].numpy()) - ref).max() < 1e-4
    with pytest.raises(ValueError, match="multiple of 4"):
        LoPFNet(grid=(6, 6, 4))
    for use_2d, use_3d in ((True, False), (False, True)):
        m = LoPFNet(use_2d=use_2d, use_3d=use_3d).eval()
        with torch.inference_mode():
            ref = m(x2[:, :145], torch.rand(20, 1, 8, 8, 4)).numpy()
        assert ref.shape == (20, 2)


def save_checkpoint(path: Path, grid=(8, 8, 4)) -> None:
    spec = FeatureSpec(grid=grid)
    Classifier(LoPFNet(grid=grid, n_2d=spec.n_2d), spec, {"f1_mean": 1, "f1_std": 1, "f2_mean": 1, "f2_std": 1}).save(
        path
    )


def test_checkpoint_problems_are_clear(tmp_path: Path):
    good = tmp_path / "good.pt"
    save_checkpoint(good)
    assert Classifier.load(good).spec.grid == (8, 8, 4)
    with pytest.raises(ConfigError, match="no such checkpoint"):
        Classifier.load(tmp_path / "none.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"\x00not a checkpoint" * 10)
    with pytest.raises(ConfigError, match="junk.pt: not a readable checkpoint"):
        Classifier.load(junk)
    other = tmp_path / "other.pt"
    torch.save({"hello": 1}, other)
    with pytest.raises(ConfigError, match="not a lopf detector checkpoint"):
        Classifier.load(other)
    small = tmp_path / "small.pt"
    save_checkpoint(small, grid=(4, 4, 4))
    with pytest.raises(ConfigError, match=r"voxel grid is 4 × 4 × 4, the config asks for 8 × 8 × 4"):
        Classifier.load(small, grid=(8, 8, 4))
    broken = tmp_path / "broken.pt"
    ckpt = torch.load(good, weights_only=True)
    ckpt["hparams"]["grid"] = [4, 4, 4]
    torch.save(ckpt, broken)
    with pytest.raises(ConfigError, match="corrupt checkpoint"):
        Classifier.load(broken)


@pytest.fixture(scope="module")
def detector():
    return Detector.from_config(LopfConfig())


@pytest.fixture(scope="module")
def joining_detector():
    return Detector.from_config(load_config(None, {"clustering": {"join_m": 0.38}}))


@pytest.mark.parametrize("join", [False, True])
@pytest.mark.parametrize("case", ["empty", "one point", "nan and inf", "all ground", "half a million points"])
def test_bad_frames_give_empty_or_plausible_results(detector, joining_detector, case, join):
    if join:  # pieces joined too (clustering.join_m)
        detector = joining_detector
    if case == "empty":
        pts = make_points(np.zeros((0, 3)))
    elif case == "one point":
        pts = make_points(np.array([[1.0, 0.0, 0.0]]), ring=np.array([3]))
    elif case == "nan and inf":
        xyz = RNG.normal(size=(1000, 3)) * 5
        xyz[::3] = np.nan
        xyz[1::7] = np.inf
        pts = make_points(xyz)
    elif case == "all ground":
        xy = RNG.uniform(-10, 10, (20000, 2))
        pts = make_points(np.c_[xy, np.full(len(xy), -0.9)], ring=RNG.integers(0, 16, len(xy)))
    else:
        pts = make_points(RNG.uniform(-30, 30, (500_000, 3)), ring=RNG.integers(0, 16, 500_000))
    out = detector.detect(pts)
    assert len(out.clusters.labels) == len(pts)
    if case in ("empty", "one point", "all ground"):
        assert out.detections == []


def test_config_sections_drive_the_detector(tmp_path: Path):
    path = tmp_path / "c.yaml"
    path.write_text("clustering:\n  min_points: 50\nroi:\n  max_range_m: 8\n")
    cfg = load_config(path)
    det = Detector.from_config(cfg, front_end_only=True)
    assert det.clusterer.min_points == 50 and det.max_range == 8


def test_a_real_dense_scan_without_rings_keeps_a_pedestrian_whole():
    """KITTI frame 000000 (HDL-64E, no ring field): the labelled pedestrian at 8.9 m, 377 points, is one
    cluster, not its rings."""
    from lopf.io.labels import read_labels

    root = shared("kitti-object-openpcdet-pr653/training")
    src = open_source(root / "velodyne")
    frame = next(iter(src))
    person = next(b for b in read_labels(root, [p.name for p in src.files]).get(0).objects if b.is_person)
    seg = Detector.from_config(LopfConfig(), front_end_only=True).segment(frame.points)
    xyz = np.stack([frame.points[a] for a in "xyz"], 1).astype(np.float64)
    labels = seg.frame_labels()[person.contains(xyz) & ~seg.ground]
    counts = np.bincount(labels[labels >= 0])
    assert counts.max() >= 0.9 * (labels >= 0).sum() and counts.max() >= 250


def _found(frame, label, out, box) -> bool:
    """A labelled person is found when a person detection's cluster has most of its points in the box."""
    xyz = frame.xyz.astype(np.float64)
    inside = box.contains(xyz) & (out.clusters.labels >= 0)
    if not inside.any():
        return False
    counts = np.bincount(out.clusters.labels[out.clusters.labels >= 0], minlength=len(out.clusters))
    hits = np.bincount(out.clusters.labels[inside], minlength=len(out.clusters))
    return bool(np.any(out.clusters.is_person & (hits * 2 > counts)))


def _people(name: str, seed: int, frames: range, detector):
    """(distance, speed, found) of each person within 15 m with 10 points or more, in the given frames of a
    scenario."""
    from lopf.io.labels import label_frame

    sim = Simulation(make_scenario(name, seed=seed))
    detector.reset()
    seen = []
    for i in frames:
        frame, record = sim.frame(i)
        out = detector.detect(frame.points)
        label = label_frame(record)
        boxes = [b for b in label.objects if b.is_person]
        for person, box in zip(sim.world.people, boxes, strict=True):
            d = float(np.hypot(*box.center_m[:2]))
            if d <= 15 and box.contains(frame.xyz.astype(np.float64)).sum() >= 10:
                speed = float(person.path.state(i / sim.spec.rate_hz)[1][0])
                seen.append((d, speed, _found(frame, label, out, box)))
    return np.array(seen)


def test_shipped_detector_finds_walking_standing_and_close_people(detector):
    """Fresh seeds (the checkpoint was trained on seeds 0-5): walking and standing people, and the 1-2 m slice of
    a followed person, are found."""
    seen = np.vstack(
        [_people(name, 311, range(0, 200, 8), detector) for name in ("cluttered-3", "crossing", "room-single")]
    )
    d, speed, found = seen.T
    walking, standing, close = speed >= 0.05, speed < 0.05, d < 2.0
    assert walking.sum() > 30 and standing.sum() > 10 and close.sum() > 10
    assert found[walking].mean() >= 0.85 and found[standing].mean() >= 0.85 and found[close].mean() >= 0.85


def test_shipped_detector_sees_two_people_side_by_side(detector):
    seen = _people("side-by-side", 312, range(0, 120, 6), detector)
    assert len(seen) > 30 and seen[:, 2].mean() >= 0.85


def test_shipped_checkpoint_is_small_and_describes_itself():
    from lopf.detection.classifier import shipped_checkpoint

    path = shipped_checkpoint()
    assert path.stat().st_size < 3e6
    clf = Classifier.load()
    assert clf.spec.grid == (8, 8, 4) and clf.meta["clusters"] > 20_000 and clf.meta["test"]["accuracy"] > 0.9


def test_cluster_summary_gives_counts_centroids_and_the_cues_of_each_cluster():
    from lopf.detection.kernels import cluster_summary
    from lopf.types import INTENSITY_BANDS

    rng = np.random.default_rng(0)
    n = 300
    xyz = rng.uniform(-1, 1, (n, 3))
    labels = np.r_[np.zeros(120), np.ones(100), -np.ones(80)].astype(np.int64)
    height = rng.uniform(0, 2, n)
    frame_intensity = rng.uniform(0, 150, 400).astype(np.float32)  # of the frame's points
    index = rng.permutation(400)[:n]  # each point's index in the frame
    frame_intensity[index[3]] = np.nan
    edges = np.asarray(INTENSITY_BANDS)
    cnt, centroid, hist, top, profile = cluster_summary(xyz, labels, 2, frame_intensity, index, height, edges)
    for c in (0, 1):
        m = labels == c
        inten, h = frame_intensity[index[m]].astype(np.float64), height[m]
        assert cnt[c] == m.sum() and top[c] == h.max()
        np.testing.assert_allclose(centroid[c], xyz[m].mean(axis=0))
        band = np.clip(np.searchsorted(edges, inten, side="right") - 1, 0, len(edges) - 2)  # nan: the last band
        np.testing.assert_allclose(hist[c], np.bincount(band, minlength=len(edges) - 1) / m.sum())
        for j, (lo, hi) in enumerate(((0.2, 0.8), (1.0, 1.5))):
            part = inten[(h >= lo) & (h < hi)]
            np.testing.assert_allclose(profile[c, j], part.mean() if len(part) >= 3 else np.nan)
    # without intensities and without a ground plane: uniform bands, no top, no profile
    _, _, hist, top, profile = cluster_summary(xyz, labels, 2, np.zeros(0, np.float32), index, np.zeros(0), edges)
    assert np.allclose(hist, 1 / (len(edges) - 1)) and np.isnan(top).all() and np.isnan(profile).all()
