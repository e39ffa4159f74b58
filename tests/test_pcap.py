"""Packet captures: link types, pcapng, foreign traffic, cut and malformed packets, broken files."""

import struct
from pathlib import Path

import numpy as np
import pytest

from conftest import run_lopf, shared
from lopf.errors import SourceError
from lopf.io import open_source
from lopf.io.pcap import iter_udp, write_pcap
from lopf.io.velodyne import encode_packets
from lopf.sensors import VLP16


def vlp16_packets(n=200, rate_hz=10.0):
    t_us = np.arange(12 * n) * VLP16.block_duration_us
    az = np.mod(t_us * rate_hz * 1e-6 * 36000, 36000)
    dist = np.full((12 * n, 32), 5.0)
    payloads = encode_packets(VLP16, az, dist, np.full(dist.shape, 50), t_us[::12])
    return [(1_000_000_000 + int(t * 1000), p) for t, p in zip(t_us[::12], payloads, strict=True)]


def reference_counts(path: Path):
    return [len(f) for f in open_source(path)]


def test_foreign_traffic_and_bad_packets_are_skipped_and_counted(tmp_path: Path):
    good = vlp16_packets()
    clean = tmp_path / "clean.pcap"
    write_pcap(clean, [(t, 2368, p) for t, p in good])
    dirty_dgrams = []
    for k, (t, p) in enumerate(good):
        dirty_dgrams.append((t, 2368, p))
        if k % 20 == 0:
            dirty_dgrams.append((t + 1, 5353, b"mdns chatter"))  # foreign port
            dirty_dgrams.append((t + 2, 2368, p[:600]))  # cut datagram on the data port
            dirty_dgrams.append((t + 3, 2368, b"\x00" * 1206))  # no block flags
            dirty_dgrams.append((t + 4, 8308, b"\x00" * 512))  # a position packet
    dirty = tmp_path / "dirty.pcap"
    write_pcap(dirty, dirty_dgrams)
    src = open_source(dirty)
    assert [len(f) for f in src] == reference_counts(clean)
    assert src.skipped == {"foreign packets": 10, "malformed data packets": 20}
    proc = run_lopf("run", dirty, "--out", tmp_path / "res")
    assert "skipped: malformed data packets: 20" in proc.stdout


def test_capture_cut_short_keeps_what_is_whole(tmp_path: Path, caplog):
    path = tmp_path / "cut.pcap"
    write_pcap(path, [(t, 2368, p) for t, p in vlp16_packets()])
    data = path.read_bytes()
    path.write_bytes(data[:-500])
    src = open_source(path)
    frames = list(src)
    assert sum(len(f) for f in frames) == 199 * 12 * 32  # the last packet is lost, nothing else
    assert src.skipped == {"cut short": 1}
    assert "capture ends inside the packet" in caplog.text


def test_snapped_packets_are_counted_as_cut(tmp_path: Path):
    path = tmp_path / "snap.pcap"
    write_pcap(path, [(t, 2368, p) for t, p in vlp16_packets(50)])
    data = bytearray(path.read_bytes())
    # rewrite the first record as captured with a 100-byte snap length
    incl, orig = struct.unpack_from("<II", data, 24 + 8)
    record = data[24 : 24 + 16 + incl]
    snapped = record[:16] + record[16 : 16 + 100]
    struct.pack_into("<I", snapped, 8, 100)
    path.write_bytes(bytes(data[:24]) + bytes(snapped) + bytes(data[24 + 16 + incl :]))
    src = open_source(path)
    list(src)
    assert src.skipped == {"cut short": 1}


def pcapng(datagram_frames: list[tuple[int, bytes]], link: int = 1) -> bytes:
    """A minimal pcapng: section header, one interface (µs resolution), enhanced packet blocks."""

    def block(btype: int, body: bytes) -> bytes:
        body += b"\x00" * (-len(body) % 4)
        n = 12 + len(body)
        return struct.pack("<II", btype, n) + body + struct.pack("<I", n)

    out = block(0x0A0D0D0A, struct.pack("<IHHq", 0x1A2B3C4D, 1, 0, -1))
    out += block(1, struct.pack("<HHI", link, 0, 65535))
    for stamp_ns, frame in datagram_frames:
        ts = stamp_ns // 1000
        out += block(6, struct.pack("<IIIII", 0, ts >> 32, ts & 0xFFFFFFFF, len(frame), len(frame)) + frame)
    return out


def ethernet_frames(path: Path) -> list[tuple[int, bytes]]:
    data = path.read_bytes()
    pos, out = 24, []
    while pos < len(data):
        sec, usec, incl, _ = struct.unpack_from("<IIII", data, pos)
        out.append((sec * 10**9 + usec * 1000, data[pos + 16 : pos + 16 + incl]))
        pos += 16 + incl
    return out


def test_pcapng_and_linux_cooked_captures_read_like_pcap(tmp_path: Path):
    classic = tmp_path / "classic.pcap"
    write_pcap(classic, [(t, 2368, p) for t, p in vlp16_packets()])
    frames = ethernet_frames(classic)
    ng = tmp_path / "capture.pcapng"
    ng.write_bytes(pcapng(frames))
    assert reference_counts(ng) == reference_counts(classic)
    assert [f.stamp_ns for f in open_source(ng)] == [f.stamp_ns for f in open_source(classic)]
    # Linux cooked (SLL): 16-byte header whose last two bytes are the ethertype
    sll = tmp_path / "cooked.pcapng"
    sll.write_bytes(
        pcapng([(t, b"\x00\x00\x00\x01\x00\x06" + b"\x00" * 8 + b"\x08\x00" + f[14:]) for t, f in frames], link=113)
    )
    assert reference_counts(sll) == reference_counts(classic)


def test_real_captures_have_position_packets_and_nothing_foreign():
    src = open_source(shared("rust-lidar-utils-velodyne-pcap/hdl32_example.pcap"), config=None)
    list(src)
    assert src.stats.counts["position packets"] == 100 and src.stats.counts["data packets"] == 876
    assert src.skipped == {}
    n = sum(1 for _ in iter_udp(shared("rust-lidar-utils-velodyne-pcap/hdl32_example.pcap")))
    assert n == 976


@pytest.mark.parametrize(
    "content, needle",
    [
        (b"", "too short to be a packet capture"),
        (b"hello, this is not a capture at all" * 3, "not a pcap or pcapng capture"),
    ],
)
def test_files_that_are_not_captures(tmp_path: Path, content: bytes, needle: str):
    path = tmp_path / "x.pcap"
    path.write_bytes(content)
    with pytest.raises(SourceError, match=needle) as err:
        list(open_source(path))
    assert str(path) in str(err.value)
    proc = run_lopf("info", path, check=False)
    assert proc.returncode == 2 and needle in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_capture_without_velodyne_packets(tmp_path: Path):
    path = tmp_path / "dns.pcap"
    write_pcap(path, [(10**9 + k, 53, b"query") for k in range(5)])
    proc = run_lopf("info", path, check=False)
    assert proc.returncode == 2
    assert "no Velodyne data packets" in proc.stderr and "5 foreign packets" in proc.stderr
