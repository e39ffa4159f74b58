"""Replay a packet capture onto the network, as the sensor would send it: data packets (and position packets)
with their original timing scaled by `rate`. A simulated scenario (`sim:NAME[:SEED]`) is first recorded as a
VLP-16 capture (its scans encoded as data packets) and replayed the same way.

    lopf replay FILE [--to 127.0.0.1:2368] [--rate 1.0] [--loop]
"""

from __future__ import annotations

import socket
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from lopf.errors import SourceError
from lopf.io.pcap import iter_udp
from lopf.live import parse_host_port


@dataclass
class ReplayStats:
    data: int = 0
    position: int = 0
    other: int = 0
    passes: int = 0
    late_ms_max: float = 0.0  # how far behind its schedule the most delayed datagram went out


def capture_of(source: str, workdir: Path) -> Path:
    """The capture to replay: a pcap/pcapng file, or a simulated scenario recorded as one."""
    if source.startswith("sim:"):
        from lopf.sim.record import record
        from lopf.sim.suite import make_scenario

        parts = source.split(":")
        spec = make_scenario(parts[1], seed=int(parts[2]) if len(parts) > 2 and parts[2] else 0)
        return record(spec, workdir / "sim", "pcap")
    path = Path(source)
    if not path.is_file():
        raise SourceError(f"{path}: no such capture")
    return path


def replay(
    path: Path,
    to: str = "127.0.0.1:2368",
    rate: float = 1.0,
    loop: bool = False,
    data_port: int = 2368,
    position_port: int = 8308,
    stop: Callable[[], bool] | None = None,
    max_passes: int | None = None,
) -> ReplayStats:
    """Send the capture's data packets to `to` and its position packets to the same host on position_port, on
    the capture's clock divided by `rate`."""
    if rate <= 0:
        raise SourceError(f"rate {rate}: must be above 0")
    host, port = parse_host_port(to, "--to")
    datagrams = [(d.stamp_ns, d.dst_port, d.payload) for d in iter_udp(path)]
    if not datagrams:
        raise SourceError(f"{path}: no UDP datagrams to replay")
    stats = ReplayStats()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
    try:
        while True:
            t0 = time.perf_counter()
            first = datagrams[0][0]
            for stamp_ns, dst, payload in datagrams:
                if stop is not None and stop():
                    return stats
                due = t0 + (stamp_ns - first) * 1e-9 / rate
                wait = due - time.perf_counter()
                if wait > 0:  # sleep, not spin: on the robot's own computer a spinning replay takes a core
                    time.sleep(wait)
                stats.late_ms_max = max(stats.late_ms_max, (time.perf_counter() - due) * 1e3)
                if dst == position_port:
                    sock.sendto(payload, (host, position_port))
                    stats.position += 1
                elif dst == data_port:
                    sock.sendto(payload, (host, port))
                    stats.data += 1
                else:
                    stats.other += 1
            stats.passes += 1
            if not loop or (max_passes is not None and stats.passes >= max_passes):
                return stats
    finally:
        sock.close()


def replay_source(source: str, **kw) -> ReplayStats:
    with tempfile.TemporaryDirectory(prefix="lopf-replay-") as tmp:
        return replay(capture_of(source, Path(tmp)), **kw)
