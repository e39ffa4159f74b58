"""Velodyne packet decoding and rotation assembly: against VeloView's reference counts, against the
velodyne-decoder package on real captures, and against known geometry encoded into packets."""

import logging

import numpy as np
import pytest

from conftest import shared
from lopf.io import open_source
from lopf.io.bag import BagSource
from lopf.io.pcap import PcapSource
from lopf.io.velodyne import (
    DUAL,
    LAST,
    STRONGEST,
    PacketDecoder,
    RotationAssembler,
    StreamDecoder,
    assemble,
    encode_packets,
)
from lopf.sensors import HDL32E, VLP16, VLP32C, get_sensor


def reference_rotations(packets, model) -> list[np.ndarray]:
    """velodyne-decoder's rotations of (stamp_s, payload) packets, cut at azimuth 0."""
    vd = pytest.importorskip("velodyne_decoder")
    cfg = vd.Config()
    cfg.model, cfg.min_range, cfg.max_range, cfg.cut_angle = model, 0.0, 1e9, 0.0
    dec = vd.StreamDecoder(cfg)
    out = [r[1] for st, data in packets if (r := dec.decode(st, data, True)) is not None]
    last = dec.finish(True)
    return out + ([last[1]] if last is not None else [])


def pcap_packets(source: PcapSource):
    return [(dg.stamp_ns * 1e-9, dg.payload) for dg in source.packets()]


def spherical(points: np.ndarray):
    xyz = np.stack([points["x"], points["y"], points["z"]], 1).astype(np.float64)
    return np.linalg.norm(xyz, axis=1), np.degrees(np.arctan2(xyz[:, 1], xyz[:, 0])), xyz[:, 2]


def assert_same_points_in_order(ours: np.ndarray, ref: np.ndarray, skip: np.ndarray | None = None):
    """Same count and firing order; same ring and intensity; geometry within the azimuth rounding of the
    reference (it interpolates firing azimuths to 0.01° steps) and its calibration constants."""
    assert len(ours) == len(ref)
    assert np.array_equal(ours["ring"], ref["ring"].astype(np.uint16))
    assert np.array_equal(ours["intensity"], ref["intensity"])
    r1, a1, z1 = spherical(ours)
    r2, a2, z2 = spherical(ref)
    keep = np.ones(len(ours), bool) if skip is None else ~skip
    assert np.abs(r1 - r2).max() < 0.01
    assert np.abs(z1 - z2).max() < 0.02
    assert np.abs((a1 - a2 + 180) % 360 - 180)[keep].max() < 0.05


def test_veloview_reference_frame_counts():
    """VeloView's own test expectations for these two files (Testing/vlp-16.test, Testing/monterey.test)."""
    vlp16 = open_source(shared("veloview-testing-pcap/vlp-16-test-90deg-1-50-frames.pcap"))
    counts = [len(f) for f in vlp16]
    assert len(counts) == 52
    assert (counts[0], counts[2], counts[16], counts[51]) == (5736, 13898, 13860, 274)
    src = PcapSource(shared("veloview-testing-pcap/monterey-first-100-packets.pcap"), HDL32E)
    counts = [len(f) for f in src]
    assert len(counts) == 19 and (counts[0], counts[2], counts[18]) == (27649, 49485, 396)
    assert src.skipped == {}


@pytest.mark.parametrize(
    "relpath, sensor, model",
    [
        ("rust-lidar-utils-velodyne-pcap/velodyne_example.pcap", VLP16, "VLP16"),
        ("veloview-testing-pcap/monterey-first-100-packets.pcap", HDL32E, "HDL32E"),
        ("rust-lidar-utils-velodyne-pcap/hdl32_example.pcap", HDL32E, "HDL32E"),
    ],
)
def test_pcap_rotations_match_velodyne_decoder(relpath, sensor, model):
    vd = pytest.importorskip("velodyne_decoder")
    src = PcapSource(shared(relpath), sensor)
    ours = list(src)
    ref = reference_rotations(pcap_packets(src), getattr(vd.Model, model))
    assert_same_points_in_order(np.concatenate([f.points for f in ours]), np.concatenate(ref))
    # rotation by rotation: both cut at sensor azimuth 0 (we at the block, as VeloView; it at the firing), so
    # away from the cut each rotation holds the same points
    assert len(ours) == len(ref)
    for frame, theirs in zip(ours, ref, strict=True):
        n1, n2 = (int(((a > 2) & (a < 358)).sum()) for a in (sensor_azimuth(frame.points), sensor_azimuth(theirs)))
        assert abs(n1 - n2) <= 0.01 * n2


def sensor_azimuth(points: np.ndarray) -> np.ndarray:
    """Degrees clockwise from the sensor's forward axis, as the packets count them."""
    return np.mod(np.degrees(np.arctan2(-points["y"], points["x"])), 360.0)


def test_real_vlp16_capture_with_hdl32e_product_byte_decodes_as_vlp16(caplog):
    caplog.set_level(logging.WARNING)
    frames = list(open_source(shared("rust-lidar-utils-velodyne-pcap/velodyne_vlp16.pcap")))
    assert any("product byte 0x21" in r.message and "vlp16" in r.message for r in caplog.records)
    pts = np.concatenate([f.points for f in frames])
    assert set(np.unique(pts["ring"])) == set(range(16))
    ground = pts[pts["ring"] == 0]
    assert -1.7 < np.median(ground["z"]) < -1.4  # the flat ground below the sensor on the lowest beam
    assert np.median(np.hypot(ground["x"], ground["y"])) == pytest.approx(1.545 / np.tan(np.radians(15)), rel=0.05)


def nebula_bag_packets(folder, sensor):
    src = BagSource(shared(folder), sensor=sensor)
    packets = [
        (p.stamp.sec + p.stamp.nanosec * 1e-9, p.data.tobytes()) for _, _, msg in src._messages() for p in msg.packets
    ]
    return src, packets


def test_dual_return_bag_matches_velodyne_decoder():
    from scipy.spatial import cKDTree

    vd = pytest.importorskip("velodyne_decoder")
    src, packets = nebula_bag_packets("nebula-vlp16-ros2bag/vlp16_rosbag2", VLP16)
    assert {p[1][1204] for p in packets} == {DUAL}
    ours = np.concatenate([f.points for f in src])
    ref = np.concatenate(reference_rotations(packets, vd.Model.VLP16))
    assert len(ours) == len(ref)  # both keep both returns, the strongest once when it equals the last
    for ring in np.unique(ours["ring"]):  # the two order dual returns differently: compare as point sets
        a, b = ours[ours["ring"] == ring], ref[ref["ring"] == ring]
        assert len(a) == len(b)
        xa = np.stack([a["x"], a["y"], a["z"]], 1)
        xb = np.stack([b["x"], b["y"], b["z"]], 1)
        assert cKDTree(xb).query(xa)[0].max() < 0.01 and cKDTree(xa).query(xb)[0].max() < 0.01


def stream_decoded(decoder: PacketDecoder, packets, chunk: int):
    """Frames as lopf live makes them: each rotation decoded while it is assembled, packet by packet."""
    asm, stream, out = RotationAssembler(), StreamDecoder(decoder, chunk), []
    for payload, stamp_ns in packets:
        done = asm.add(payload, stamp_ns)
        if done is not None:
            out.append(stream.finish(done))
        stream.update(asm.current)
    last = asm.finish()
    return out + ([stream.finish(last)] if last is not None else [])


@pytest.mark.parametrize("chunk", [1, 8])
def test_rotations_decoded_as_their_packets_come_are_the_rotations_decoded_whole(chunk):
    """Real captures (single and dual return, VLP-16 and HDL-32E), every return mode: the same points, bit for
    bit, in the same order, and the same stamps."""
    cases = [
        ("rust-lidar-utils-velodyne-pcap/velodyne_example.pcap", VLP16),
        ("veloview-testing-pcap/vlp-16-test-90deg-1-50-frames.pcap", VLP16),
        ("rust-lidar-utils-velodyne-pcap/hdl32_example.pcap", HDL32E),
    ]
    streams = [(s, [(dg.payload, dg.stamp_ns) for dg in PcapSource(shared(p), s).packets()]) for p, s in cases]
    _, dual = nebula_bag_packets("nebula-vlp16-ros2bag/vlp16_rosbag2", VLP16)
    streams.append((VLP16, [(payload, int(st * 1e9)) for st, payload in dual]))
    for sensor, packets in streams:
        for mode in ("both", "strongest", "last"):
            whole = [PacketDecoder(sensor, mode).decode(r) for r in assemble(packets)]
            streamed = stream_decoded(PacketDecoder(sensor, mode), packets, chunk)
            assert len(streamed) == len(whole) > 1
            for a, b in zip(streamed, whole, strict=True):
                assert (a.index, a.stamp_ns, a.name) == (b.index, b.stamp_ns, b.name)
                assert a.points.dtype == b.points.dtype and a.points.tobytes() == b.points.tobytes()


def test_dual_return_modes_select_returns():
    src = BagSource(shared("nebula-vlp16-ros2bag/vlp16_rosbag2"), sensor=VLP16)
    both = sum(len(f) for f in src)
    strongest = sum(len(f) for f in BagSource(src.path, sensor=VLP16, return_mode="strongest"))
    last = sum(len(f) for f in BagSource(src.path, sensor=VLP16, return_mode="last"))
    assert max(strongest, last) < both < strongest + last


def test_vlp32c_bag_matches_velodyne_decoder():
    vd = pytest.importorskip("velodyne_decoder")
    src, packets = nebula_bag_packets("nebula-vlp16-ros2bag/vlp32_rosbag2", VLP32C)
    ours = np.concatenate([f.points for f in src])
    ref = np.concatenate(reference_rotations(packets, vd.Model.VLP32C))
    # This sensor's field of view is cut (azimuths 91°-270° are not sent). velodyne-decoder interpolates the
    # blocks at the gap's edges across it; we do not. Compare azimuths away from those edges.
    sensor_az = sensor_azimuth(ours)
    assert not np.any((sensor_az > 96) & (sensor_az < 265))
    near_gap = ((sensor_az > 84) & (sensor_az < 96)) | ((sensor_az > 265) & (sensor_az < 277))
    assert near_gap.mean() < 0.15
    assert_same_points_in_order(ours, ref, skip=near_gap)


def synthetic_blocks(sensor, seconds=0.25, rate_hz=10.0, seed=0):
    """Block azimuths, distances (0: no return) and intensities of `seconds` of a sensor spinning at rate_hz."""
    rng = np.random.default_rng(seed)
    n_packets = int(np.ceil(seconds * 1e6 / (12 * sensor.block_duration_us)))
    n_blocks = 12 * n_packets
    t_us = np.arange(n_blocks) * sensor.block_duration_us
    az = np.mod(t_us * rate_hz * 1e-6 * 36000.0, 36000.0)
    dist = rng.uniform(1.0, 40.0, (n_blocks, 32))
    dist[rng.random(dist.shape) < 0.1] = 0.0  # no return
    refl = rng.integers(0, 256, (n_blocks, 32))
    return az, np.round(dist / sensor.distance_resolution_m) * sensor.distance_resolution_m, refl, t_us[::12]


def decode_all(sensor, payloads, stamps_us, return_mode="both"):
    dec = PacketDecoder(sensor, return_mode)
    rots = assemble((p, int(s * 1000)) for p, s in zip(payloads, stamps_us, strict=True))
    return [dec.decode(r) for r in rots]


@pytest.mark.parametrize("sensor", [VLP16, get_sensor("puck-hires"), HDL32E, VLP32C], ids=lambda s: s.name)
def test_encoded_packets_decode_to_their_geometry(sensor):
    az, dist, refl, stamps = synthetic_blocks(sensor)
    frames = decode_all(sensor, encode_packets(sensor, az, dist, refl, stamps, STRONGEST), stamps)
    assert len(frames) >= 2
    pts = np.concatenate([f.points for f in frames])
    assert len(pts) == int((dist > 0).sum())
    laser = np.arange(32) % sensor.lasers_per_firing
    expect_r = dist[dist > 0]
    r, _, z = spherical(pts)
    elev = np.radians(np.asarray(sensor.elevations_deg))[np.broadcast_to(laser, dist.shape)[dist > 0]]
    v_off = np.asarray(sensor.vertical_offsets_m)[np.broadcast_to(laser, dist.shape)[dist > 0]]
    np.testing.assert_allclose(z, expect_r * np.sin(elev) + v_off * np.cos(elev), atol=1e-4)
    np.testing.assert_allclose(np.hypot(r, 0), np.hypot(expect_r, v_off), atol=1e-4)
    assert np.array_equal(pts["intensity"], refl[dist > 0].astype(np.float32))
    assert np.array_equal(np.unique(pts["ring"]), np.arange(sensor.n_rings))
    full = frames[1]  # a whole rotation: one turn of azimuth, 0.1 s of firing times
    assert np.ptp(sensor_azimuth(full.points)) > 359
    assert 0.099 < full.points["t"].max() < 0.101 and full.points["t"].min() == 0
    assert (frames[1].stamp_ns - frames[0].stamp_ns) > 0


def test_dual_and_last_return_packets():
    sensor = VLP16
    az, dist, refl, stamps = synthetic_blocks(sensor)
    az[1::2] = az[0::2]  # dual: blocks in pairs of one azimuth, even = last return, odd = strongest
    last, strongest = dist[0::2].copy(), dist[1::2].copy()
    same = np.random.default_rng(3).random(last.shape) < 0.5
    strongest[same] = last[same]
    dist[0::2], dist[1::2] = last, strongest
    stamps = np.arange(len(az) // 12) * 2 * 12 * 55.296 * 0.5  # a dual packet spans half the time
    payloads = encode_packets(sensor, az, dist, refl, stamps * 2, DUAL)
    n_both = sum(len(f) for f in decode_all(sensor, payloads, stamps * 2, "both"))
    n_strongest = sum(len(f) for f in decode_all(sensor, payloads, stamps * 2, "strongest"))
    n_last = sum(len(f) for f in decode_all(sensor, payloads, stamps * 2, "last"))
    assert n_last == int((last > 0).sum()) and n_strongest == int((strongest > 0).sum())
    assert n_both == n_last + int(((strongest > 0) & ~same).sum())
    az2, dist2, refl2, stamps2 = synthetic_blocks(sensor, seed=5)
    frames = decode_all(sensor, encode_packets(sensor, az2, dist2, refl2, stamps2, LAST), stamps2)
    assert sum(len(f) for f in frames) == int((dist2 > 0).sum())


def test_rotations_are_cut_at_the_azimuth_wrap():
    sensor = VLP16
    az, dist, refl, stamps = synthetic_blocks(sensor, seconds=0.5)
    frames = decode_all(sensor, encode_packets(sensor, az, dist, refl, stamps), stamps)
    wraps = int((np.diff(az) < 0).sum())
    assert len(frames) == wraps + 1
    for f in frames[1:-1]:
        first_block = f.points["t"] < sensor.block_duration_us * 1e-6
        assert sensor_azimuth(f.points)[first_block].min() < 0.5  # starts at the wrap
