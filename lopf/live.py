"""Live following from a Velodyne's UDP stream: receive, assemble rotations, run the pipeline, send commands.

Two processes. The receiver owns the sockets: it reads every datagram as it arrives (data packets, and position
packets when a position port is open), counts foreign and malformed ones, counts packets the sensor sent that
never arrived (from the gaps in the packets' µs stamps), assembles rotations, decodes each as its packets come
(so that only the last few are left when it ends), and puts each whole rotation in a queue of
`queue_rotations`; when the pipeline falls behind, the oldest whole rotation is dropped and counted. The
receiver is a process of its own so that the pipeline's Python never delays a read (a thread would wait for the
interpreter lock at every packet). A rotation's points reach the pipeline through shared memory. The pipeline
(the caller's process) takes rotations, runs the Follower, sends each command as one JSON datagram `{stamp_ns,
v_mps, w_radps, target_id, state, reason}` and writes the results folder. A watchdog sends a stop whenever no
rotation has come for `following.stale_s`; the end of the run sends a final stop.
"""

from __future__ import annotations

import ctypes
import errno
import json
import logging
import multiprocessing as mp
import socket
import statistics
import sys
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from lopf.errors import LopfError
from lopf.io.velodyne import (
    PACKET_SIZE,
    POINT_DTYPE,
    RETURN_MODE_NAMES,
    PacketDecoder,
    Rotation,
    RotationAssembler,
    StreamDecoder,
    encode_packets,
    packet_problem,
)
from lopf.sensors import Sensor
from lopf.types import Command, CommandReason, Frame

log = logging.getLogger(__name__)

RCVBUF_BYTES = 16 << 20  # ~10 s of VLP-16 dual-return packets


class LiveError(LopfError):
    """A socket that cannot be opened or an address that does not resolve."""


def parse_host_port(text: str, what: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise LiveError(f"{what} {text!r}: expected HOST:PORT, e.g. 127.0.0.1:9000")
    try:
        info = socket.getaddrinfo(host, int(port), socket.AF_INET, socket.SOCK_DGRAM)
    except socket.gaierror as err:
        raise LiveError(f"{what} {text!r}: the host does not resolve ({err.strerror})") from None
    return info[0][4][0], int(port)


def open_udp(addr: str, port: int, what: str) -> socket.socket:
    """A bound UDP socket with a large receive buffer, or a clear error."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for opt in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if opt is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, RCVBUF_BYTES)
            break
        except OSError:
            continue
    try:
        sock.bind((addr, port))
    except OSError as err:
        sock.close()
        why = {
            errno.EADDRINUSE: "the port is in use (another lopf live, a driver or VeloView?)",
            errno.EADDRNOTAVAIL: "no interface of this machine has that address",
            errno.EACCES: "permission denied (ports below 1024 need privileges)",
        }.get(err.errno, err.strerror or str(err))
        raise LiveError(f"cannot receive {what} on {addr}:{port}: {why}") from None
    except (socket.gaierror, OverflowError, TypeError) as err:
        sock.close()
        raise LiveError(f"cannot receive {what} on {addr!r}:{port}: {err}") from None
    sock.settimeout(0.05)
    return sock


@dataclass
class LiveStats:
    packets: int = 0
    position_packets: int = 0
    ignored: Counter = field(default_factory=Counter)  # foreign / malformed datagrams, by why
    lost_packets: int = 0  # sent by the sensor (by their stamps) but never received
    rotations: int = 0
    dropped_rotations: int = 0  # whole rotations dropped because the pipeline was behind
    processed: int = 0
    latency_ms: list[float] = field(default_factory=list)  # last packet of a rotation -> its command sent
    return_modes: set = field(default_factory=set)
    watchdog_stops: int = 0
    commands_sent: int = 0
    rotation_packets: list[int] = field(default_factory=list)  # packets of each rotation assembled
    unprocessed: int = 0  # rotations still waiting when the run ended

    def summary(self) -> dict:
        lat = np.asarray(self.latency_ms) if self.latency_ms else None
        return {
            "data_packets": self.packets,
            "position_packets": self.position_packets,
            "ignored_datagrams": dict(self.ignored),
            "lost_packets": self.lost_packets,
            "rotations": self.rotations,
            "dropped_rotations": self.dropped_rotations,
            "processed_rotations": self.processed,
            "unprocessed_at_end": self.unprocessed,
            "latency_ms_p50": None if lat is None else float(np.percentile(lat, 50)),
            "latency_ms_p95": None if lat is None else float(np.percentile(lat, 95)),
            "return_modes": sorted(self.return_modes),
            "watchdog_stops": self.watchdog_stops,
            "commands_sent": self.commands_sent,
        }


@dataclass
class Received:
    """A rotation from the receiving process: its Frame (the points wait in slot `slot` until taken, when
    one is given), how many packets it had, and when its last packet came (ns, the clock of time.time_ns)."""

    frame: Frame
    packets: int
    last_packet_ns: int
    slot: int = -1
    n_points: int = 0


class Slots:
    """Shared memory for rotations' points on their way from the receiving process to the pipeline's: `n` slots
    of `capacity` points, each with a flag (1: written, not yet taken). Taking a rotation's points is one copy
    of their bytes (0.03 ms for a VLP-16 rotation; pickling them through the pipe took 1 ms, and a structured
    array copies field by field, slowly). A rotation that finds no slot free, or too many points for one, goes
    through the pipe."""

    def __init__(self, ctx, n: int, capacity: int):
        self.n, self.capacity = n, capacity
        self.raw = ctx.RawArray(ctypes.c_uint8, 64 + n * capacity * POINT_DTYPE.itemsize)
        self._map()

    def _map(self) -> None:
        buf = np.frombuffer(self.raw, dtype=np.uint8)
        self.flags = buf[: self.n]
        self.data = buf[64:].reshape(self.n, -1)

    def __getstate__(self):
        return {"n": self.n, "capacity": self.capacity, "raw": self.raw}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._map()

    def put(self, points: np.ndarray) -> int:
        """The slot now holding `points`, or -1 when none is free or they do not fit."""
        if len(points) > self.capacity:
            return -1
        free = np.flatnonzero(self.flags == 0)
        if not len(free):
            return -1
        j = int(free[0])
        self.data[j, : points.nbytes] = np.ascontiguousarray(points).view(np.uint8)
        self.flags[j] = 1
        return j

    def take(self, j: int, n: int) -> np.ndarray:
        points = self.data[j, : n * POINT_DTYPE.itemsize].copy().view(POINT_DTYPE)
        self.flags[j] = 0
        return points

    def release(self, j: int) -> None:
        if j >= 0:
            self.flags[j] = 0


def synthetic_rotation(sensor: Sensor) -> Rotation:
    """One packet of returns at 5 m, as one rotation (for warming the decoder up)."""
    packet = encode_packets(sensor, np.arange(12) * 20.0, np.full((12, 32), 5.0), np.zeros((12, 32)), [0])
    return Rotation(index=0, packets=packet, stamps_ns=[0])


class _Receiving:
    """The receiving side, run in its own process: reads the sockets as fast as packets come (no lock shared
    with the pipeline), counts, assembles and decodes rotations and sends each whole rotation to the pipeline's
    process."""

    def __init__(
        self,
        data: socket.socket,
        position: socket.socket | None,
        conn,
        stop_event,
        maxlen: int,
        sensor: Sensor,
        return_mode: str,
        slots: Slots,
    ):
        self.data, self.position, self.conn, self.stop_event = data, position, conn, stop_event
        data.settimeout(0.05)  # a socket handed to another process comes without its timeout
        self.decoder = PacketDecoder(sensor, return_mode, warn=False)  # the pipeline warns, from the stats
        self.stream = StreamDecoder(self.decoder)
        self.slots = slots
        self.stats = {
            "packets": 0,
            "position_packets": 0,
            "ignored": {},
            "lost_packets": 0,
            "return_modes": [],
            "dropped_rotations": 0,
            "rotations": 0,
        }
        self.rotation_packets: list[int] = []  # packets of each rotation assembled (sent with the last stats)
        # rotations waiting for the pipeline: the newest `maxlen`, handed over by a thread so that reading the
        # socket never waits for the pipeline
        self.out: deque = deque()
        self.maxlen = maxlen
        self.cv = threading.Condition()
        self.done = False
        self.assembler = RotationAssembler()
        self._last_us: int | None = None
        self._last_ns = 0
        self._gaps: deque[int] = deque(maxlen=64)
        self._n_gaps = 0
        self._period: float | None = None

    def _handover(self) -> None:
        while True:
            with self.cv:
                while not self.out and not self.done:
                    self.cv.wait(0.1)
                if not self.out and self.done:
                    return
                item = self.out.popleft()
            try:
                self.conn.send(item)
            except OSError:
                return

    def run(self) -> None:
        buf = bytearray(65536)
        view = memoryview(buf)
        handover = threading.Thread(target=self._handover, daemon=True)
        handover.start()
        StreamDecoder(self.decoder).finish(synthetic_rotation(self.decoder.sensor))  # compiled before the stream
        self.conn.send(("ready",))
        try:
            while not self.stop_event.is_set():
                if self.position is not None:
                    self._drain_position()
                try:
                    n = self.data.recv_into(buf)
                except TimeoutError:
                    # the stream paused: the rotation begun is whole as far as it goes
                    if self.assembler.current.packets and time.time_ns() - self._last_ns > 200_000_000:
                        rot = self.assembler.finish()
                        if rot is not None:
                            self._send(rot)
                    continue
                self._last_ns = time.time_ns()
                self._packet(bytes(view[:n]), self._last_ns)

            self._put(("stats", {**self._snapshot(), "rotation_packets": self.rotation_packets}))
        except BaseException as err:  # noqa: BLE001 - reported by the pipeline's process
            self._put(("error", f"{type(err).__name__}: {err}"))
        finally:
            with self.cv:
                self.done = True
                self.cv.notify()
            handover.join(timeout=2.0)

    def _snapshot(self) -> dict:
        return {
            **self.stats,
            "ignored": dict(self.stats["ignored"]),
            "return_modes": list(self.stats["return_modes"]),
            "products": sorted(self.decoder.product_warned),
        }

    def _put(self, item, rotation: bool = False) -> None:
        with self.cv:
            if rotation and sum(1 for i in self.out if i[0] == "rotation") >= self.maxlen:
                k = next(j for j, i in enumerate(self.out) if i[0] == "rotation")
                self.slots.release(self.out[k][1].slot)
                del self.out[k]
                self.stats["dropped_rotations"] += 1
            self.out.append(item)
            self.cv.notify()

    def _drain_position(self) -> None:
        while True:
            try:
                self.position.recv(2048, socket.MSG_DONTWAIT)
            except OSError:
                return
            self.stats["position_packets"] += 1

    def _packet(self, payload: bytes, recv_ns: int) -> None:
        problem = packet_problem(payload)
        if problem:
            why = "not a data packet" if len(payload) != PACKET_SIZE else "malformed data packet"
            self.stats["ignored"][why] = self.stats["ignored"].get(why, 0) + 1
            return
        self.stats["packets"] += 1
        mode = RETURN_MODE_NAMES[payload[1204]]
        if mode not in self.stats["return_modes"]:
            self.stats["return_modes"].append(mode)
        self._count_lost(int.from_bytes(payload[1200:1204], "little"))
        rot = self.assembler.add(payload, recv_ns)
        if rot is not None:
            self._send(rot)
        try:  # decode the rotation begun while its packets come (a failure shows when it ends)
            self.stream.update(self.assembler.current)
        except Exception:  # noqa: BLE001
            pass

    def _count_lost(self, stamp_us: int) -> None:
        last, self._last_us = self._last_us, stamp_us
        if last is None:
            return
        gap = (stamp_us - last) % 3_600_000_000
        if gap == 0 or gap > 1_000_000:  # a repeated stamp (dual return pairs) or a restart: no count
            return
        self._gaps.append(gap)
        self._n_gaps += 1
        if self._n_gaps % 16 == 0:  # the packet period, from the recent gaps (not at every packet)
            self._period = statistics.median(self._gaps)
        if self._period is not None and gap > 1.5 * self._period:
            self.stats["lost_packets"] += int(round(gap / self._period)) - 1

    def _send(self, rot: Rotation) -> None:
        self.stats["rotations"] += 1
        self.rotation_packets.append(len(rot.packets))
        try:
            frame = self.stream.finish(rot)
        except Exception as err:  # noqa: BLE001 - a bad rotation must not end the run
            why = "undecodable rotation"
            self.stats["ignored"][why] = self.stats["ignored"].get(why, 0) + 1
            self._put(("warning", f"rotation {rot.index} not decoded: {type(err).__name__}: {err}"))
            return
        n, slot = len(frame), self.slots.put(frame.points)
        if slot >= 0:  # the points go through shared memory, the rest through the pipe
            frame = replace(frame, points=frame.points[:0])
        item = Received(frame, len(rot.packets), rot.stamps_ns[-1], slot, n)
        self._put(("rotation", item, self._snapshot()), rotation=True)


def _receive(*args) -> None:
    _Receiving(*args).run()


class Receiver:
    """The pipeline's side of the receiving process: whole decoded rotations, the oldest dropped beyond
    `maxlen`; `decoder` warns of packets of another sensor model."""

    SLOT_POINTS = 120_000  # a VLP-16 at 5 Hz in dual-return mode gives about 115,000 points a rotation

    def __init__(
        self,
        data: socket.socket,
        position: socket.socket | None,
        stats: LiveStats,
        decoder: PacketDecoder,
        maxlen: int = 2,
    ):
        ctx = mp.get_context("spawn")  # a fresh interpreter: nothing of the pipeline (threads, locks) is shared
        self.stats, self.maxlen, self.decoder = stats, maxlen, decoder
        self.queue: deque[Received] = deque()
        self.error: str | None = None
        self.parent_dropped = 0
        self._conn, child = ctx.Pipe(duplex=False)
        self._stop = ctx.Event()
        # slots for the rotations queued at either end and one on its way (more wait in the pipe)
        self.slots = Slots(ctx, min(2 * maxlen + 1, 8), self.SLOT_POINTS)
        args = (data, position, child, self._stop, maxlen, decoder.sensor, decoder.return_mode, self.slots)
        self._proc = ctx.Process(target=_receive, args=args, daemon=True)
        self._child = child

    def start(self, timeout: float = 30.0) -> None:
        """Start the receiving process and wait until it reads the socket."""
        self._proc.start()
        self._child.close()
        if not self._conn.poll(timeout) or self._conn.recv()[0] != "ready":
            self._proc.terminate()
            raise LiveError("the receiving process did not start")

    def _merge(self, snap: dict) -> None:
        s = self.stats
        s.packets, s.position_packets, s.lost_packets = snap["packets"], snap["position_packets"], snap["lost_packets"]
        s.rotations = snap["rotations"]
        s.dropped_rotations = self.parent_dropped + snap["dropped_rotations"]
        if "rotation_packets" in snap:
            s.rotation_packets = snap["rotation_packets"]
        s.ignored = Counter(snap["ignored"])
        s.return_modes = set(snap["return_modes"])
        self.decoder.note_products(snap["products"])

    def _drain(self, timeout: float) -> None:
        try:
            ready = self._conn.poll(timeout)
            while ready:
                msg = self._conn.recv()
                if msg[0] == "rotation":
                    item = msg[1]
                    if item.slot >= 0:  # copy the points out and free the slot at once
                        item.frame.points = self.slots.take(item.slot, item.n_points)
                        item.slot = -1
                    if len(self.queue) >= self.maxlen:
                        self.queue.popleft()
                        self.parent_dropped += 1
                    self.queue.append(item)
                    self._merge(msg[2])
                elif msg[0] == "stats":
                    self._merge(msg[1])
                elif msg[0] == "warning":
                    log.warning("%s", msg[1])
                else:
                    self.error = msg[1]
                ready = self._conn.poll(0)
        except (EOFError, OSError):
            if self.error is None and not self._stop.is_set():
                self.error = "the receiving process ended"

    def take(self, timeout: float) -> Received | None:
        """The oldest rotation kept (after taking in all that arrived), or None after `timeout`."""
        self._drain(0 if self.queue else timeout)
        return self.queue.popleft() if self.queue else None

    def stop(self) -> None:
        self._stop.set()
        deadline = time.monotonic() + 3.0
        while self._proc.is_alive() and time.monotonic() < deadline:
            self._drain(0.05)  # it may be handing over rotations still: take them, or it cannot end
            self._proc.join(timeout=0.01)
        self._drain(0)
        if self._proc.is_alive():
            self._proc.terminate()
        self._conn.close()


class CommandSender:
    def __init__(self, host: str, port: int):
        self.addr = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.errors = 0

    def send(self, cmd: Command) -> bool:
        try:
            self.sock.sendto(json.dumps(cmd.to_json()).encode(), self.addr)
            return True
        except OSError as err:  # nobody listening (ICMP refused) and the like: the loop goes on
            self.errors += 1
            if self.errors == 1:
                log.warning("command to %s:%d not sent: %s", *self.addr, err)
            return False

    def close(self) -> None:
        self.sock.close()


@dataclass
class LiveOptions:
    bind: str = "0.0.0.0"
    port: int = 2368
    position_port: int | None = 8308
    cmd: tuple[str, int] = ("127.0.0.1", 9000)
    duration_s: float | None = None
    queue_rotations: int = 2
    status: bool = True


def warm_up(cfg) -> None:
    """One detection and corridor check on a synthetic scan with a throwaway detector: the first real rotation
    then costs what the next ones do (no compilation, no loading on the clock; a compilation there took about a
    second, and rotations were dropped). The receiving process warms its decoder up itself."""
    from lopf.detection.detector import Detector
    from lopf.following.controller import obstacle_distance
    from lopf.points import make_points

    rng = np.random.default_rng(0)
    az = np.repeat(np.linspace(-np.pi, np.pi, 900, endpoint=False), 16)
    ring = np.tile(np.arange(16), 900)
    el = np.radians(-15 + 2 * ring)
    r = rng.uniform(2, 20, len(az))
    xyz = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], 1)
    points = make_points(xyz, intensity=rng.uniform(0, 100, len(az)).astype(np.float32), ring=ring)
    ground = Detector.from_config(cfg).detect(points).ground
    obstacle_distance(points, ground, cfg.following, np.zeros(2))


class LiveRun:
    """`lopf live`: one run, into its own results folder."""

    def __init__(self, cfg, sensor, options: LiveOptions, folder: Path, rrd: Path | None = None):
        if cfg.odometry.background is None:  # live: registration off the frame loop unless the config says
            cfg = cfg.model_copy(update={"odometry": cfg.odometry.model_copy(update={"background": True})})
        self.cfg, self.sensor, self.opt, self.folder, self.rrd = cfg, sensor, options, folder, rrd
        self.stats = LiveStats()
        self.stop_event = threading.Event()
        self.ready = threading.Event()  # set once packets are read and the pipeline is warm

    def run(self) -> dict:
        from lopf.config import dump_config
        from lopf.io.results import ResultsWriter
        from lopf.pipeline import Follower
        from lopf.viz import make_visualizer

        opt, stats = self.opt, self.stats
        data = open_udp(opt.bind, opt.port, "data packets")
        position = None
        if opt.position_port:
            try:
                position = open_udp(opt.bind, opt.position_port, "position packets")
            except LiveError as err:
                log.warning("%s; going on without position packets", err)
        sender = CommandSender(*opt.cmd)
        decoder = PacketDecoder(self.sensor, self.cfg.source.return_mode)  # decoding is the receiving process's
        receiver = Receiver(data, position, stats, decoder, opt.queue_rotations)
        receiver.start()
        follower = Follower.from_config(self.cfg)
        follower.odometry.defer_hand_over()  # a rotation goes to the odometry process once its command is sent
        warm_up(self.cfg)  # compile and load everything before the first rotation comes
        writer = ResultsWriter(self.folder, dump_config(self.cfg), Follower.STAGES)
        viz = make_visualizer(self.rrd, self.cfg.viz)
        stale_s = self.cfg.following.stale_s
        self.ready.set()
        t_start = time.monotonic()
        last_rotation = t_start
        last_status = t_start
        state, tid = "none", None
        try:
            while not self.stop_event.is_set():
                now = time.monotonic()
                if opt.duration_s is not None and now - t_start >= opt.duration_s:
                    break
                if receiver.error is not None:
                    raise LiveError(f"receiving stopped: {receiver.error}")
                got = receiver.take(0.05)
                if got is None:
                    if time.monotonic() - last_rotation > stale_s:  # the watchdog
                        cmd = Command(time.time_ns(), 0.0, 0.0, CommandReason.STALE_DATA, tid, state)
                        stats.watchdog_stops += 1
                        stats.commands_sent += sender.send(cmd)
                else:
                    last_rotation = time.monotonic()
                    frame = got.frame  # its index is the rotation's, as offline
                    result = follower.step(frame, now_ns=time.time_ns())
                    cmd = result.command
                    stats.commands_sent += sender.send(cmd)
                    stats.latency_ms.append((time.time_ns() - got.last_packet_ns) * 1e-6)
                    follower.odometry.hand_over()
                    stats.processed += 1
                    state, tid = result.target.status.value, result.target.target_id
                    writer.write(result, 0.0)
                    viz.log_frame(frame, result)
                if opt.status and time.monotonic() - last_status >= 1.0:
                    last_status = time.monotonic()
                    self._status(t_start, state)
        except KeyboardInterrupt:
            pass
        finally:
            receiver.stop()
            stats.unprocessed = len(receiver.queue)
            stats.commands_sent += sender.send(Command(time.time_ns(), 0.0, 0.0, CommandReason.STOPPED, tid, state))
            sender.close()
            data.close()
            if position is not None:
                position.close()
            follower.close()
            writer.close()
            viz.close()
            if opt.status and sys.stderr.isatty():
                sys.stderr.write("\n")
        summary = {"live": stats.summary(), "issues": dict(follower.issues)}
        if follower.odometry.failures:
            summary["issues"]["odometry failures (extrapolated)"] = follower.odometry.failures
        if decoder.product_warned:
            summary["issues"]["packets of another sensor model"] = sorted(f"0x{p:02x}" for p in decoder.product_warned)
        writer.write_metrics(summary)
        return summary

    def _status(self, t_start: float, state: str) -> None:
        s = self.stats
        elapsed = max(time.monotonic() - t_start, 1e-9)
        lat = np.percentile(s.latency_ms[-50:], 50) if s.latency_ms else float("nan")
        line = (
            f"{s.processed / elapsed:5.1f} rot/s  latency {lat:5.1f} ms  target {state:10s}  "
            f"lost packets {s.lost_packets}  dropped rotations {s.dropped_rotations}  "
            f"ignored {sum(s.ignored.values())}"
        )
        if sys.stderr.isatty():
            sys.stderr.write("\r" + line)
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()
