"""Velodyne data packets: decoding (a compiled pass over whole rotations), rotation assembly, and encoding.

A data packet is 1206 bytes: 12 blocks of (flag 0xFFEE, azimuth in 0.01°, 32 × (distance, reflectivity)),
a µs time stamp (from the top of the hour), a return-mode byte and a product byte. Rotations are cut at the
azimuth wrap, block by block, as VeloView does. The configured sensor decides the geometry; a product byte that
disagrees is reported, not trusted (real VLP-16 captures carry the HDL-32E byte).
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from lopf.points import STANDARD_FIELDS
from lopf.sensors import PRODUCT_NAMES, Sensor
from lopf.types import Frame

log = logging.getLogger(__name__)

PACKET_SIZE = 1206
BLOCK_FLAG = 0xEEFF  # bytes FF EE read as little-endian uint16
STRONGEST, LAST, DUAL = 0x37, 0x38, 0x39
RETURN_MODE_NAMES = {STRONGEST: "strongest", LAST: "last", DUAL: "dual"}
HOUR_US = 3_600_000_000

_BLOCK = np.dtype([("flag", "<u2"), ("azimuth", "<u2"), ("ch", [("dist", "<u2"), ("refl", "u1")], (32,))])
PACKET_DTYPE = np.dtype([("blocks", _BLOCK, (12,)), ("stamp_us", "<u4"), ("mode", "u1"), ("product", "u1")])
assert PACKET_DTYPE.itemsize == PACKET_SIZE


def packet_problem(payload: bytes | memoryview) -> str | None:
    """Why a datagram is not a Velodyne data packet, or None when it is one."""
    if len(payload) != PACKET_SIZE:
        return f"{len(payload)} bytes, not {PACKET_SIZE}"
    payload = bytes(payload)
    if payload[0:1200:100] != _FLAG_LO or payload[1:1200:100] != _FLAG_HI:
        return "a data block does not start with 0xFFEE"
    if payload[1204] not in RETURN_MODE_NAMES:
        return f"unknown return-mode byte 0x{payload[1204]:02x}"
    return None


POINT_DTYPE = np.dtype([(k, v) for k, v in STANDARD_FIELDS.items()])  # what make_points gives these fields
_FLAG_LO, _FLAG_HI = b"\xff" * 12, b"\xee" * 12
_AZIMUTHS = struct.Struct("<" + "H98x" * 12)  # the 12 block azimuths, from byte 2


@dataclass
class Rotation:
    """The packets of one rotation: blocks [first_block, 12) of the first packet ... [0, end_block) of the last."""

    index: int
    packets: list[bytes] = field(default_factory=list)
    stamps_ns: list[int] = field(default_factory=list)
    first_block: int = 0
    end_block: int = 12


class PacketDecoder:
    """Turns the packets of a rotation into a Frame of the standard point fields."""

    def __init__(self, sensor: Sensor, return_mode: str = "both", frame_id: str = "velodyne", warn: bool = True):
        self.sensor, self.return_mode, self.frame_id, self.warn = sensor, return_mode, frame_id, warn
        laser = np.arange(32) % sensor.lasers_per_firing
        elev = np.radians(np.asarray(sensor.elevations_deg))[laser]
        self._slot_us = sensor.slot_offsets_us()
        # per channel of a block: its share of the block's azimuth step, azimuth offset (0.01°), cos and sin of
        # its elevation, vertical offset (m), ring, firing time in the block (µs)
        self._constants = np.ascontiguousarray(
            np.stack(
                [
                    self._slot_us / sensor.block_duration_us,
                    np.asarray(sensor.azimuth_offsets_deg)[laser] * 100.0,
                    np.cos(elev),
                    np.sin(elev),
                    np.asarray(sensor.vertical_offsets_m)[laser],
                    sensor.ring_of_laser()[laser],
                    self._slot_us,
                ]
            ),
            dtype=np.float64,
        )
        self.product_warned: set[int] = set()

    def decode(self, rot: Rotation) -> Frame:
        pk = np.frombuffer(b"".join(rot.packets), dtype=PACKET_DTYPE)
        ref = self.reference(pk[:1], rot.first_block)
        return self.frame(rot, self.points(pk, ref, rot.first_block, rot.end_block))

    def reference(self, first: np.ndarray, first_block: int) -> tuple[int, float]:
        """The time origin of a rotation from its first packet (a (1,) PACKET_DTYPE array) and block: that
        packet's µs stamp and the first point's time after it (µs)."""
        dual = first["mode"][0] == DUAL
        block = first_block // 2 if dual else first_block
        return int(first["stamp_us"][0]), block * self.sensor.block_duration_us + self._slot_us[0]

    def points(self, pk: np.ndarray, ref: tuple[int, float], first_block: int = 0, end_block: int = 12) -> np.ndarray:
        """The points of consecutive packets of one rotation (PACKET_DTYPE), from block `first_block` of the
        first to block `end_block` of the last, times after the rotation's `reference`. The packets of a
        rotation decoded in several runs give, concatenated, the points of decoding them at once."""
        self._check_product(pk)
        blocks = pk["blocks"]
        dual = pk["mode"] == DUAL
        az = blocks["azimuth"].astype(np.float64)  # (P, 12), 0.01°
        dist = blocks["ch"]["dist"]
        keep = dist > 0
        keep[0, :first_block] = False
        keep[-1, end_block:] = False
        keep &= self._return_mask(dist, dual)
        rel_us = np.mod(pk["stamp_us"].astype(np.int64) - ref[0], HOUR_US).astype(np.float64)
        block_idx = np.where(dual[:, None], np.arange(12) // 2, np.arange(12)).astype(np.float64)
        points = np.empty(int(np.count_nonzero(keep)), dtype=POINT_DTYPE)
        _decode_points(
            dist,
            blocks["ch"]["refl"],
            keep,
            az,
            _azimuth_steps(az, dual),
            rel_us,
            block_idx * self.sensor.block_duration_us,
            self._constants,
            self.sensor.distance_resolution_m,
            ref[1],
            points,
        )
        return points

    def frame(self, rot: Rotation, points: np.ndarray) -> Frame:
        """The Frame of a rotation's decoded points, stamped at its first block."""
        block_us = (rot.first_block // (2 if rot.packets[0][1204] == DUAL else 1)) * self.sensor.block_duration_us
        stamp_ns = rot.stamps_ns[0] + int(round(block_us * 1e3))
        return Frame(
            points=points, stamp_ns=stamp_ns, index=rot.index, frame_id=self.frame_id, name=f"rotation {rot.index}"
        )

    def _return_mask(self, dist: np.ndarray, dual: np.ndarray) -> np.ndarray:
        """Which returns of dual-return packets to keep: even blocks hold the last, odd the strongest return."""
        mask = np.ones(dist.shape, dtype=bool)
        if not dual.any():
            return mask
        odd = np.zeros(12, dtype=bool)
        odd[1::2] = True
        if self.return_mode == "last":
            mask[dual] &= ~odd[None, :, None]
        elif self.return_mode == "strongest":
            mask[dual] &= odd[None, :, None]
        else:  # both: the strongest return once when it is the last return too
            same = np.zeros(dist.shape, dtype=bool)
            same[:, 1::2] = dist[:, 1::2] == dist[:, 0::2]
            mask &= ~(same & dual[:, None, None])
        return mask

    def _check_product(self, pk: np.ndarray) -> None:
        self.note_products(int(p) for p in np.unique(pk["product"]))

    def note_products(self, products: Iterable[int]) -> None:
        """Warn once for each product byte that is not the configured sensor's (`warn` off: only note it)."""
        for product in products:
            if product != self.sensor.product_id and product not in self.product_warned:
                self.product_warned.add(product)
                if not self.warn:
                    continue
                log.warning(
                    "packets carry product byte 0x%02x (%s) but the configured sensor is %s; decoding "
                    "as %s (set source.sensor if that is wrong)",
                    product,
                    PRODUCT_NAMES.get(product, "unknown"),
                    self.sensor.name,
                    self.sensor.name,
                )


@njit(cache=True)
def _decode_points(dist, refl, keep, az, step, rel_us, block_us, const, resolution, t0, out):
    """Fill `out` with the points of the kept slots, in packet, block, channel order: (P, 12, 32) distances
    (counts), reflectivities and the mask kept; (P, 12) block azimuths and their steps (0.01°); (P,) packet
    times and (P, 12) block starts (µs) after the first packet; `const` (7, 32) of PacketDecoder."""
    n = 0
    for p in range(dist.shape[0]):
        for b in range(12):
            for ch in range(32):
                if not keep[p, b, ch]:
                    continue
                a = np.radians(np.mod(az[p, b] + step[p, b] * const[0, ch] + const[1, ch], 36000.0) * 0.01)
                r = dist[p, b, ch] * resolution
                cos_el, sin_el, v_off = const[2, ch], const[3, ch], const[4, ch]
                xy = r * cos_el - v_off * sin_el
                out[n]["x"] = xy * np.cos(a)
                out[n]["y"] = -xy * np.sin(a)
                out[n]["z"] = r * sin_el + v_off * cos_el
                out[n]["intensity"] = refl[p, b, ch]
                out[n]["ring"] = np.uint16(const[5, ch])
                out[n]["t"] = (rel_us[p] + block_us[p, b] + const[6, ch] - t0) * 1e-6
                n += 1


@njit(cache=True)
def _azimuth_steps(az, dual):
    """(P, 12) azimuth advance over one block (firing sequence pair for dual), in 0.01°.

    The last block of a packet takes the step before it; a step across a gap in the data (a sensor with a
    restricted field of view, lost packets) takes the packet's median step instead of spanning the gap.
    """
    out = np.empty(az.shape)
    for p in range(az.shape[0]):
        every = 2 if dual[p] else 1  # dual: the blocks of a pair share an azimuth
        n = 12 // every
        step = np.empty(n)
        for j in range(n - 1):
            step[j] = np.mod(az[p, (j + 1) * every] - az[p, j * every], 36000.0)
        step[n - 1] = step[n - 2]
        median = np.median(step)
        for j in range(n):
            v = step[j] if step[j] <= 2 * median + 5 else median
            for b in range(j * every, (j + 1) * every):
                out[p, b] = v
    return out


class RotationAssembler:
    """Collects data packets and hands back each rotation when the azimuth wraps."""

    def __init__(self):
        self.current = Rotation(index=0)
        self.last_azimuth = -1
        self.n_rotations = 0

    def add(self, payload: bytes, stamp_ns: int) -> Rotation | None:
        """Add one valid data packet; returns the rotation it completed, if any."""
        azimuths = _AZIMUTHS.unpack_from(payload, 2)
        split, prev = None, self.last_azimuth
        for j, az in enumerate(azimuths):
            if az < prev:
                split = j
                break
            prev = az
        self.last_azimuth = azimuths[-1]
        done = None
        if split is not None:
            if split > 0:  # the blocks before the wrap end the current rotation
                self.current.packets.append(payload)
                self.current.stamps_ns.append(stamp_ns)
                self.current.end_block = split
            if self.current.packets:
                done = self.current
                self.n_rotations += 1
            self.current = Rotation(index=self.n_rotations, first_block=split)
        self.current.packets.append(payload)
        self.current.stamps_ns.append(stamp_ns)
        return done

    def finish(self) -> Rotation | None:
        """The last, partial rotation (None when empty)."""
        done, self.current = self.current, Rotation(index=self.n_rotations + 1)
        if not done.packets:
            return None
        self.n_rotations += 1
        return done


class StreamDecoder:
    """Decodes the rotation being assembled as its packets come, `chunk` packets at a time, and one at a time over
    its last `chunk` packets (counted from the length of the rotation before), so that when its last packet
    arrives only that one is left: `update` after each packet, `finish` with the rotation done. The Frame is the
    one `PacketDecoder.decode` gives the whole rotation, point for point."""

    def __init__(self, decoder: PacketDecoder, chunk: int = 8):
        self.decoder, self.chunk = decoder, chunk
        self._last_len = 0  # packets of the last rotation finished
        self._rot: Rotation | None = None
        self._parts: list[np.ndarray] = []
        self._done = 0  # packets of self._rot decoded
        self._ref: tuple[int, float] = (0, 0.0)

    def _follow(self, rot: Rotation) -> None:
        if rot is not self._rot:
            self._rot, self._parts, self._done = rot, [], 0
            first = np.frombuffer(rot.packets[0], dtype=PACKET_DTYPE)
            self._ref = self.decoder.reference(first, rot.first_block)

    def _decode(self, rot: Rotation, stop: int, end_block: int) -> None:
        pk = np.frombuffer(b"".join(rot.packets[self._done : stop]), dtype=PACKET_DTYPE)
        first_block = rot.first_block if self._done == 0 else 0
        self._parts.append(self.decoder.points(pk, self._ref, first_block, end_block))
        self._done = stop

    def update(self, rot: Rotation) -> None:
        """Decode the packets of `rot` (being assembled) that came since, once there are `chunk` of them. Its
        last packet waits: it may yet end the rotation at a block before the last."""
        if not rot.packets:
            return
        self._follow(rot)
        waiting = len(rot.packets) - 1 - self._done
        if waiting >= self.chunk or (waiting and len(rot.packets) >= self._last_len - self.chunk):
            self._decode(rot, len(rot.packets) - 1, 12)

    def finish(self, rot: Rotation) -> Frame:
        """The Frame of `rot`, now whole."""
        self._follow(rot)
        if self._done < len(rot.packets):
            self._decode(rot, len(rot.packets), rot.end_block)
        parts, self._rot, self._parts = self._parts, None, []
        self._last_len = len(rot.packets)
        # joined as bytes: numpy copies a packed structured array field by field, 30 times slower
        points = parts[0] if len(parts) == 1 else np.concatenate([p.view(np.uint8) for p in parts]).view(POINT_DTYPE)
        return self.decoder.frame(rot, points)


def assemble(packets: Iterable[tuple[bytes, int]]) -> Iterator[Rotation]:
    """Rotations from (valid data packet, stamp_ns) pairs, the last partial one included."""
    asm = RotationAssembler()
    for payload, stamp_ns in packets:
        rot = asm.add(payload, stamp_ns)
        if rot is not None:
            yield rot
    rot = asm.finish()
    if rot is not None:
        yield rot


def decode_range(
    rotations: Iterable[Rotation], decoder: PacketDecoder, start: int = 0, stop: int | None = None
) -> Iterator[Frame]:
    """Decode only the rotations with start <= index < stop."""
    for rot in rotations:
        if stop is not None and rot.index >= stop:
            return
        if rot.index >= start:
            yield decoder.decode(rot)


def encode_packets(
    sensor: Sensor,
    azimuth_cdeg: np.ndarray,
    distance_m: np.ndarray,
    intensity: np.ndarray,
    stamp_us: np.ndarray,
    mode: int = STRONGEST,
) -> list[bytes]:
    """Data packets from per-block azimuths (B,) in 0.01°, (B, 32) distances (0 = no return) and intensities,
    and per-packet device µs stamps (B/12,). B must be a multiple of 12."""
    n_blocks = len(azimuth_cdeg)
    if n_blocks % 12:
        raise ValueError(f"{n_blocks} blocks is not a whole number of packets (12 blocks each)")
    pk = np.zeros(n_blocks // 12, dtype=PACKET_DTYPE)
    blocks = pk["blocks"].reshape(-1)
    blocks["flag"] = BLOCK_FLAG
    blocks["azimuth"] = np.mod(np.round(azimuth_cdeg), 36000).astype(np.uint16)
    counts = np.round(np.asarray(distance_m) / sensor.distance_resolution_m)
    blocks["ch"]["dist"] = np.clip(counts, 0, 65535).astype(np.uint16)
    blocks["ch"]["refl"] = np.clip(np.round(intensity), 0, 255).astype(np.uint8)
    pk["blocks"] = blocks.reshape(-1, 12)
    pk["stamp_us"] = np.mod(np.asarray(stamp_us, dtype=np.int64), HOUR_US)
    pk["mode"] = mode
    pk["product"] = sensor.product_id
    return [p.tobytes() for p in pk]
