"""Packet captures (libpcap and pcapng) of Velodyne UDP streams, and writing such captures.

`iter_udp(path)` walks a capture and yields each UDP datagram over IPv4/IPv6 (Ethernet, VLAN, Linux cooked,
raw IP, loopback link types) with its capture time and byte offset, counting what is not UDP. `PcapSource`
decodes the data packets into rotations; foreign traffic, cut and malformed packets are skipped and counted.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from lopf.errors import SourceError
from lopf.io.base import Source, read_bytes
from lopf.io.velodyne import (
    RETURN_MODE_NAMES,
    PacketDecoder,
    Rotation,
    assemble,
    decode_range,
    packet_problem,
)
from lopf.sensors import Sensor
from lopf.types import Frame

log = logging.getLogger(__name__)

_PCAP_MAGIC = {
    b"\xd4\xc3\xb2\xa1": ("<", 1000),
    b"\xa1\xb2\xc3\xd4": (">", 1000),
    b"\x4d\x3c\xb2\xa1": ("<", 1),
    b"\xa1\xb2\x3c\x4d": (">", 1),
}  # (byte order, ns per tick)
_PCAPNG_MAGIC = b"\x0a\x0d\x0d\x0a"
ETHERNET, RAW_IP, LINUX_SLL, LINUX_SLL2, NULL_LOOP = 1, 101, 113, 276, 0


@dataclass(slots=True)
class Datagram:
    stamp_ns: int
    src_port: int
    dst_port: int
    payload: bytes
    offset: int  # byte offset of the packet record in the capture


class CaptureStats:
    def __init__(self):
        self.counts: dict[str, int] = {}

    def add(self, what: str) -> None:
        self.counts[what] = self.counts.get(what, 0) + 1


def iter_udp(path: Path, stats: CaptureStats | None = None) -> Iterator[Datagram]:
    """Every UDP datagram of a libpcap or pcapng capture, in file order."""
    stats = stats or CaptureStats()
    data = read_bytes(path)
    if len(data) < 24:
        raise SourceError(f"{path}: too short to be a packet capture ({len(data)} bytes)")
    if data[:4] == _PCAPNG_MAGIC:
        records = _pcapng_records(path, data, stats)
    elif data[:4] in _PCAP_MAGIC:
        records = _pcap_records(path, data, stats)
    else:
        raise SourceError(f"{path}: not a pcap or pcapng capture (magic bytes {data[:4].hex()})")
    for offset, link, stamp_ns, frame, cut in records:
        udp = _udp_of(link, frame)
        if udp is None:
            stats.add("not UDP")
            continue
        src, dst, payload, whole = udp
        if cut or not whole:
            stats.add("cut short")
            continue
        yield Datagram(stamp_ns, src, dst, payload, offset)


def _pcap_records(path: Path, data: bytes, stats: CaptureStats):
    order, tick_ns = _PCAP_MAGIC[data[:4]]
    link = struct.unpack_from(order + "I", data, 20)[0] & 0x0FFFFFFF
    head = struct.Struct(order + "IIII")
    pos, n = 24, len(data)
    while pos < n:
        if pos + 16 > n:
            stats.add("cut short")
            log.warning("%s: capture ends inside a packet header at byte %d", path, pos)
            return
        sec, frac, incl, orig = head.unpack_from(data, pos)
        if pos + 16 + incl > n:
            stats.add("cut short")
            log.warning("%s: capture ends inside the packet at byte %d", path, pos)
            return
        yield pos, link, sec * 1_000_000_000 + frac * tick_ns, data[pos + 16 : pos + 16 + incl], incl < orig
        pos += 16 + incl


def _pcapng_records(path: Path, data: bytes, stats: CaptureStats):
    order, links, pos, n = "<", [], 0, len(data)
    while pos + 12 <= n:
        if data[pos : pos + 4] == _PCAPNG_MAGIC:
            order = "<" if data[pos + 8 : pos + 12] == b"\x4d\x3c\x2b\x1a" else ">"
            links = []
        btype, blen = struct.unpack_from(order + "II", data, pos)
        if blen < 12 or pos + blen > n:
            stats.add("cut short")
            log.warning("%s: capture ends inside a block at byte %d", path, pos)
            return
        if btype == 1:  # interface description
            links.append((struct.unpack_from(order + "H", data, pos + 8)[0], _if_tsresol(data, pos, blen, order)))
        elif btype == 6 and blen >= 32:  # enhanced packet
            iface, hi, lo, incl, orig = struct.unpack_from(order + "IIIII", data, pos + 8)
            link, ns_per_tick = links[iface] if iface < len(links) else (ETHERNET, 1000)
            stamp_ns = int(((hi << 32) | lo) * ns_per_tick)
            yield pos, link, stamp_ns, data[pos + 28 : pos + 28 + incl], incl < orig
        elif btype == 3:  # simple packet
            orig = struct.unpack_from(order + "I", data, pos + 8)[0]
            incl = min(orig, blen - 16)
            yield pos, links[0][0] if links else ETHERNET, 0, data[pos + 12 : pos + 12 + incl], incl < orig
        pos += blen


def _if_tsresol(data: bytes, pos: int, blen: int, order: str) -> float:
    """ns per time stamp tick of an interface (option if_tsresol; default µs)."""
    opt = pos + 16
    while opt + 4 <= pos + blen - 4:
        code, length = struct.unpack_from(order + "HH", data, opt)
        if code == 0:
            break
        if code == 9 and length >= 1:
            v = data[opt + 4]
            return 1e9 / (2 ** (v & 0x7F) if v & 0x80 else 10**v)
        opt += 4 + (length + 3) // 4 * 4
    return 1000.0


def _udp_of(link: int, frame: bytes):
    """(src port, dst port, payload, whole) of a UDP datagram in a link-layer frame, or None."""
    if link == ETHERNET:
        if len(frame) < 14:
            return None
        ethertype, off = struct.unpack_from(">H", frame, 12)[0], 14
        while ethertype in (0x8100, 0x88A8) and len(frame) >= off + 4:  # VLAN tags
            ethertype, off = struct.unpack_from(">H", frame, off + 2)[0], off + 4
    elif link == LINUX_SLL:
        if len(frame) < 16:
            return None
        ethertype, off = struct.unpack_from(">H", frame, 14)[0], 16
    elif link == LINUX_SLL2:
        if len(frame) < 20:
            return None
        ethertype, off = struct.unpack_from(">H", frame, 0)[0], 20
    elif link in (RAW_IP, 12, 14, 228, 229):
        ethertype, off = (0x86DD if frame[:1] and frame[0] >> 4 == 6 else 0x0800), 0
    elif link == NULL_LOOP:
        family = struct.unpack_from("<I", frame, 0)[0] if len(frame) >= 4 else 0
        ethertype, off = (0x86DD if family in (24, 28, 30) else 0x0800), 4
    else:
        return None
    if ethertype == 0x0800:
        if len(frame) < off + 20 or frame[off] >> 4 != 4 or frame[off + 9] != 17:
            return None
        if struct.unpack_from(">H", frame, off + 6)[0] & 0x3FFF:  # a fragment
            return None
        off += (frame[off] & 0x0F) * 4
    elif ethertype == 0x86DD:
        if len(frame) < off + 40 or frame[off + 6] != 17:
            return None
        off += 40
    else:
        return None
    if len(frame) < off + 8:
        return None
    src, dst, length = struct.unpack_from(">HHH", frame, off)
    payload = frame[off + 8 : off + length]
    return src, dst, payload, length >= 8 and len(payload) == length - 8


class PcapSource(Source):
    """Rotations of a Velodyne capture; `skipped` counts foreign traffic and cut or malformed packets."""

    kind = "pcap"

    def __init__(
        self, path: Path, sensor: Sensor, return_mode: str = "both", data_port: int = 2368, position_port: int = 8308
    ):
        super().__init__(path)
        if not self.path.is_file():
            raise SourceError(f"{self.path}: no such file")
        self.sensor, self.return_mode = sensor, return_mode
        self.data_port, self.position_port = data_port, position_port
        self.decoder = PacketDecoder(sensor, return_mode)
        self.stats = CaptureStats()
        self._n_frames: int | None = None
        self.return_modes: set[str] = set()
        self.products: set[int] = set()

    def packets(self) -> Iterator[Datagram]:
        """The capture's valid data packets; the rest is counted in `skipped`."""
        self.stats = CaptureStats()
        for dg in iter_udp(self.path, self.stats):
            if dg.dst_port == self.position_port:
                self.stats.add("position packets")
                continue
            if dg.dst_port != self.data_port:
                self.stats.add("foreign packets")
                continue
            problem = packet_problem(dg.payload)
            if problem:
                self.stats.add("malformed data packets")
                log.debug("%s: packet at byte %d: %s", self.path, dg.offset, problem)
                continue
            self.stats.add("data packets")
            yield dg

    def rotations(self) -> Iterator[Rotation]:
        def payloads():
            for dg in self.packets():
                self.return_modes.add(RETURN_MODE_NAMES[dg.payload[1204]])
                self.products.add(dg.payload[1205])
                yield dg.payload, dg.stamp_ns

        n = 0
        for rot in assemble(payloads()):
            n += 1
            yield rot
        self._n_frames = n
        self.skipped = {k: v for k, v in self.stats.counts.items() if k not in ("data packets", "position packets")}
        if n == 0:
            raise SourceError(
                f"{self.path}: no Velodyne data packets (UDP port {self.data_port}, 1206 bytes) "
                f"in this capture; found {self._summary()}"
            )

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        return decode_range(self.rotations(), self.decoder, start, stop)

    @property
    def n_frames(self) -> int:
        if self._n_frames is None:
            for _ in self.rotations():
                pass
        return self._n_frames

    def describe(self) -> dict:
        info = super().describe()
        info.update(
            sensor=self.sensor.name,
            return_modes=sorted(self.return_modes),
            product_bytes=[f"0x{p:02x}" for p in sorted(self.products)],
            packets=dict(self.stats.counts),
        )
        return info

    def _summary(self) -> str:
        return ", ".join(f"{n} {k}" for k, n in self.stats.counts.items()) or "nothing"


def write_pcap(
    path: Path, datagrams: list[tuple[int, int, bytes]], src_ip: str = "192.168.1.201", dst_ip: str = "255.255.255.255"
) -> None:
    """A libpcap (µs) Ethernet capture of UDP datagrams given as (stamp_ns, dst_port, payload)."""
    src = bytes(int(b) for b in src_ip.split("."))
    dst = bytes(int(b) for b in dst_ip.split("."))
    out = [struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, ETHERNET)]
    for stamp_ns, port, payload in datagrams:
        udp = struct.pack(">HHHH", 2368 if port == 2368 else 8308, port, 8 + len(payload), 0) + payload
        ip = struct.pack(">BBHHHBBH4s4s", 0x45, 0, 20 + len(udp), 0, 0x4000, 64, 17, 0, src, dst)
        frame = b"\xff" * 6 + b"\x60\x76\x88\x00\x00\x00" + b"\x08\x00" + ip + udp
        sec, usec = divmod(stamp_ns // 1000, 1_000_000)
        out.append(struct.pack("<IIII", sec, usec, len(frame), len(frame)) + frame)
    Path(path).write_bytes(b"".join(out))
