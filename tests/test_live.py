"""lopf live over real UDP on 127.0.0.1: real captures replayed into it, commands received on a real socket,
garbage, the watchdog, and sockets that cannot be opened."""

import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from test_cli import read_csv

from conftest import run_lopf, shared
from lopf.config import load_config
from lopf.io.pcap import PcapSource, iter_udp
from lopf.io.velodyne import PacketDecoder
from lopf.live import LiveError, LiveOptions, LiveRun, LiveStats, Receiver, open_udp, parse_host_port
from lopf.replay import replay
from lopf.sensors import get_sensor
from lopf.sim.record import record
from lopf.sim.suite import make_scenario

VELOVIEW = "veloview-testing-pcap/vlp-16-test-90deg-1-50-frames.pcap"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class CommandListener:
    """The robot's side: a socket that collects the command datagrams."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.commands: list[tuple[float, dict]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            self.commands.append((time.monotonic(), json.loads(data)))

    def close(self):
        self._stop.set()
        self._t.join()
        self.sock.close()


def start_live(tmp_path: Path, cmd_port: int, duration: float, **cfg_over):
    port = free_port()
    cfg = load_config(None, cfg_over or None)
    opts = LiveOptions("127.0.0.1", port, None, ("127.0.0.1", cmd_port), duration, status=False)
    folder = tmp_path / f"live_{port}"
    folder.mkdir()
    run = LiveRun(cfg, get_sensor("vlp16", packets=True), opts, folder)
    out: dict = {}
    t = threading.Thread(target=lambda: out.update(run.run()), daemon=True)
    t.start()
    assert run.ready.wait(60), "lopf live did not get ready"
    return run, t, out, port, folder


def offline(path: Path) -> tuple[list[int], list[int]]:
    src = PcapSource(path, get_sensor("vlp16", packets=True))
    packets = [len(r.packets) for r in src.rotations()]
    points = [len(f) for f in src.frames()]
    return packets, points


@pytest.mark.parametrize("rate", [1.0, 2.0])
def test_replayed_capture_decodes_as_offline_and_commands_arrive(tmp_path: Path, rate: float):
    path = shared(VELOVIEW)
    listener = CommandListener()
    run, t, out, port, folder = start_live(tmp_path, listener.port, duration=2.524 / rate + 1.5)
    try:
        sent = replay(path, f"127.0.0.1:{port}", rate=rate)
        t.join(timeout=30)
    finally:
        listener.close()
    live = out["live"]
    packets, points = offline(path)
    assert sent.data == live["data_packets"] == sum(1 for d in iter_udp(path) if d.dst_port == 2368)
    assert live["lost_packets"] == 0 and live["ignored_datagrams"] == {}
    assert run.stats.rotation_packets == packets, "rotations differ from offline decoding"
    rows = read_csv(folder / "frames.csv")
    assert len(rows) == live["processed_rotations"] > 0
    assert live["processed_rotations"] + live["dropped_rotations"] + live["unprocessed_at_end"] == len(packets)
    assert all(int(r["n_points"]) == points[int(r["frame"])] for r in rows)
    cmds = [c for _, c in listener.commands]
    assert len(cmds) >= len(rows) and cmds[-1]["reason"] == "stopped"
    assert set(cmds[0]) == {"stamp_ns", "v_mps", "w_radps", "target_id", "state", "reason"}
    assert json.loads((folder / "metrics.json").read_text())["live"]["rotations"] == len(packets)


@pytest.mark.parametrize("slot_points", [Receiver.SLOT_POINTS, 10])
def test_the_receiving_process_hands_over_the_rotations_decoded_as_offline(monkeypatch, slot_points: int):
    """Decoded while their packets come, handed over through shared memory (or, with slots too small for a
    rotation, through the pipe): the offline decoding's points, bit for bit (stamped when they came)."""
    path = shared(VELOVIEW)
    sensor = get_sensor("vlp16", packets=True)
    src = PcapSource(path, sensor)
    rotations, whole = list(src.rotations()), list(src.frames())
    monkeypatch.setattr(Receiver, "SLOT_POINTS", slot_points)
    port = free_port()
    data = open_udp("127.0.0.1", port, "data packets")
    receiver = Receiver(data, None, LiveStats(), PacketDecoder(sensor), maxlen=len(whole))  # none dropped
    receiver.start()
    got = []
    try:
        replay(path, f"127.0.0.1:{port}", rate=2.0)
        deadline = time.monotonic() + 10
        while len(got) < len(whole) and time.monotonic() < deadline:
            if (item := receiver.take(0.2)) is not None:
                got.append(item)
    finally:
        receiver.stop()
        data.close()
    assert [g.frame.index for g in got] == [f.index for f in whole]
    assert [g.packets for g in got] == [len(r.packets) for r in rotations]
    for g, f in zip(got, whole, strict=True):
        assert g.frame.points.dtype == f.points.dtype and g.frame.points.tobytes() == f.points.tobytes()
    assert np.all(np.diff([g.frame.stamp_ns for g in got]) > 0)
    assert receiver.decoder.product_warned == {0x21}  # the capture's HDL-32E byte, noted from the stats


def test_garbage_does_not_stop_it_and_the_watchdog_stops_the_robot(tmp_path: Path):
    path = shared(VELOVIEW)
    listener = CommandListener()
    run, t, out, port, folder = start_live(tmp_path, listener.port, duration=4.5)
    rng = np.random.default_rng(0)
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for k in range(300):  # random sizes, and data-sized packets with a broken block flag
            n = 1206 if k % 3 == 0 else int(rng.integers(1, 1500))
            junk.sendto(rng.integers(0, 256, n, dtype=np.uint8).tobytes(), ("127.0.0.1", port))
        replay(path, f"127.0.0.1:{port}", rate=2.0)
        t_end = time.monotonic()
        t.join(timeout=30)
    finally:
        junk.close()
        listener.close()
    live = out["live"]
    assert sum(live["ignored_datagrams"].values()) == 300 and live["processed_rotations"] > 0
    stale = [(ts, c) for ts, c in listener.commands if c["reason"] == "stale data"]
    assert live["watchdog_stops"] > 0 and stale, "no stop when the stream stopped"
    first_stop = min(ts for ts, _ in stale if ts > t_end - 0.1)
    assert first_stop - t_end < 1.0 and all(c["v_mps"] == 0 and c["w_radps"] == 0 for _, c in stale)


def test_a_simulated_person_stream_makes_the_live_robot_follow(tmp_path: Path):
    """A simulated VLP-16 stream of a person walking ahead of the robot (others cross), as packets: lopf live
    picks the target and sends following commands that drive the robot forward."""
    pcap = record(make_scenario("crossing", seed=8, frames=60), tmp_path / "sim", "pcap")
    listener = CommandListener()
    run, t, out, port, folder = start_live(tmp_path, listener.port, duration=7.5)
    try:
        replay(pcap, f"127.0.0.1:{port}", rate=1.0)
        t.join(timeout=30)
    finally:
        listener.close()
    cmds = [c for _, c in listener.commands]
    tracking = [c for c in cmds if c["state"] in ("tracking", "reacquired")]
    assert len(tracking) > 20 and all(c["target_id"] is not None for c in tracking)
    assert sum(c["reason"] == "following" and c["v_mps"] > 0.1 for c in tracking) > 10
    target = read_csv(folder / "target.csv")
    assert sum(r["state"] == "tracking" for r in target) > 20


def test_sockets_and_addresses_that_cannot_be_used():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        with pytest.raises(LiveError, match="in use"):
            open_udp("127.0.0.1", port, "data packets")
    with pytest.raises(LiveError, match="no interface"):
        open_udp("10.254.253.252", free_port(), "data packets")
    with pytest.raises(LiveError, match="does not resolve"):
        parse_host_port("no-such-host.invalid:9000", "--cmd-udp")
    with pytest.raises(LiveError, match="HOST:PORT"):
        parse_host_port("localhost", "--cmd-udp")


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--cmd-udp", "no-such-host.invalid:9000"], "does not resolve"),
        (["--bind", "10.254.253.252"], "no interface of this machine"),
        (["--sensor", "hdl999"], "unknown sensor"),
    ],
)
def test_live_cli_says_what_is_wrong_in_one_line(tmp_path: Path, args, needle):
    proc = run_lopf("live", "--port", free_port(), "--duration", 1, "--out", tmp_path, *args, check=False)
    assert proc.returncode == 2 and needle in proc.stderr and "Traceback" not in proc.stderr


def test_live_cli_runs_for_its_duration_and_writes_a_results_folder(tmp_path: Path):
    listener = CommandListener()
    try:
        proc = run_lopf(
            "live",
            "--port",
            free_port(),
            "--duration",
            1.0,
            "--cmd-udp",
            f"127.0.0.1:{listener.port}",
            "--out",
            tmp_path,
            "-q",
        )
        time.sleep(0.2)
    finally:
        listener.close()
    assert "rotations processed: 0 of 0" in proc.stdout
    folder = next(tmp_path.iterdir())
    assert (folder / "metrics.json").exists() and (folder / "config.yaml").exists()
    reasons = [c["reason"] for _, c in listener.commands]
    assert "stale data" in reasons and reasons[-1] == "stopped"


def test_replay_cli_and_script_send_every_packet(tmp_path: Path):
    path = shared("rust-lidar-utils-velodyne-pcap/velodyne_vlp16.pcap")
    n_data = sum(1 for d in iter_udp(path) if d.dst_port == 2368)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(0.5)
        proc = run_lopf("replay", path, "--to", f"127.0.0.1:{rx.getsockname()[1]}", "--rate", 4)
        got = 0
        try:
            while True:
                rx.recv(2048)
                got += 1
        except TimeoutError:
            pass
    assert got == n_data and f"sent {n_data} data" in proc.stdout
    bad = run_lopf("replay", tmp_path / "none.pcap", check=False)
    assert bad.returncode == 2 and "no such capture" in bad.stderr
    script = Path(__file__).parent.parent / "scripts" / "replay_pcap.py"
    out = subprocess.run([sys.executable, script, str(path), "--rate", "8"], capture_output=True, text=True)
    assert out.returncode == 0 and f"sent {n_data} data" in out.stdout
