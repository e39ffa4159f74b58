import numpy as np

from lopf.points import make_points, standardize


def test_aliases_map_to_standard_fields_and_extras_pass_through():
    raw = np.zeros(
        3,
        dtype=[
            ("x", "f8"),
            ("y", "f8"),
            ("z", "f8"),
            ("reflectivity", "u1"),
            ("laser_number", "u2"),
            ("instance", "i4"),
        ],
    )
    raw["reflectivity"] = [1, 2, 3]
    raw["laser_number"] = [5, 6, 7]
    raw["instance"] = [9, 8, 7]
    pts, _ = standardize(raw)
    assert pts.dtype["x"] == np.float32 and pts.dtype["ring"] == np.uint16
    assert pts["intensity"].tolist() == [1, 2, 3] and pts["ring"].tolist() == [5, 6, 7]
    assert pts["instance"].tolist() == [9, 8, 7]


def test_non_finite_points_are_dropped_with_every_parallel_field():
    raw = make_points(
        np.array([[1, 0, 0], [np.nan, 0, 0], [2, np.inf, 0], [3, 0, 0]]),
        intensity=np.array([10, 20, 30, 40]),
        t=np.array([0.0, 0.01, 0.02, 0.03]),
        instance=np.array([1, 2, 3, 4]),
    )
    pts, _ = standardize(raw, 1000)
    assert pts["x"].tolist() == [1, 3]
    assert pts["intensity"].tolist() == [10, 40]
    assert pts["instance"].tolist() == [1, 4]
    np.testing.assert_allclose(pts["t"], [0.0, 0.03], atol=1e-7)


def test_times_become_seconds_from_the_first_point():
    xyz = np.zeros((3, 3))
    # ROS velodyne: float seconds relative to a stamp at the end of the sweep
    pts, stamp = standardize(make_points(xyz, t=np.array([-0.1, -0.05, 0.0])), 10_000_000_000)
    assert abs(stamp - 9_900_000_000) < 1000  # float32 times: about 1 ns of error
    np.testing.assert_allclose(pts["t"], [0.0, 0.05, 0.1], atol=1e-6)
    # Ouster: uint32 nanoseconds from the stamp
    raw = np.zeros(3, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("t", "u4")])
    raw["t"] = [0, 50_000_000, 100_000_000]
    pts, stamp = standardize(raw, 5)
    assert stamp == 5 and pts["t"].tolist() == [0.0, np.float32(0.05), np.float32(0.1)]
    # Hesai: absolute float64 seconds
    raw = np.zeros(2, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("timestamp", "f8")])
    raw["timestamp"] = [1673400472.25, 1673400472.30]
    pts, stamp = standardize(raw, None)
    assert abs(stamp - 1673400472_250_000_000) < 1000
    np.testing.assert_allclose(pts["t"], [0.0, 0.05], atol=1e-6)
