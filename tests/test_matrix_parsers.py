"""Combination matrix (issue 12), the parser rows, against the real `tiltrotor autopilot` process.

- Fault 6, the issue's exact case: a 10-byte datagram that starts a MAVLink 2 frame claiming 200
  bytes of payload, sent to the API link, then a valid COMMAND_LONG: it is answered, and so are
  the next three. (A parser that carries its buffer across datagrams swallows them: shown on
  pymavlink's own parser fed the same bytes as one stream.)
- 1,000 trials of a malformed datagram (six kinds, below) followed by a valid COMMAND_LONG: each
  answered (COMMAND_ACK) within 100 ms of wall time (the issue's budget: 8.3 control periods of
  the autopilot's 12 ms). It is a latency property of the real process, not a timing gate of the
  code: the distribution is printed (p50, p90, p99, max; docs/sitl/robustness.md has the measured
  numbers: at most 19 ms in four runs at load average 11 on 2 cores, so the budget holds with a
  margin of five, and the test stays in the default suite, 3 to 10 s).
- 100,000 fuzzed frames on each link (GCS, API, companion): the link's HEARTBEATs never pause for
  more than 1.5 s while the frames arrive, and a command is answered afterwards on the same link;
  the process exits 0 and counts the bad packets. `slow`; the default suite sends 2,000 per link.
- The peer rules of `bridge.sitl.links` on the real process: a second companion is ignored (and
  counted in the exit line) while the first lives, and takes over once it was silent for 3 s; the
  GCS link follows whoever sent the last good message.

Fuzzed frames (`FrameFuzzer`, seeded): hostile field values in the handled message types (NaN,
inf, huge, random ids; the 600-message fuzz of tests/test_sitl_autopilot.py), valid frames with one
flipped bit (bad checksum), valid frames cut short, random bytes, short starts claiming long
payloads, a valid frame followed by a partial one, MAVLink 1 frames of unknown ids, and several
valid frames in one datagram (as PX4 batches them). Frames are sent in bursts of BURST, each burst
followed by a PING that the autopilot must answer before the next burst (so the frames are read,
not dropped by a full socket buffer, and the process is seen answering all along).
"""

from __future__ import annotations

import math
import queue
import random
import re
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from support.autopilot_process import FIRST_INSTANCE, AutopilotProcess
from support.mavlink_client import MAVLINK_INT_RANGES, Client
from test_sitl_autopilot import FUZZED

from bridge.sitl.protocol import COMPANION_COMPONENT_ID, new_mavlink

INSTANCE = FIRST_INSTANCE + 15  # this module's autopilots: instances I, I + 1, I + 2 (ports + I)
ANSWER_BUDGET_S = 0.100  # a command after a malformed datagram is answered within this [wall s]
HEARTBEAT_GAP_S = 1.5  # the longest pause between two HEARTBEATs on a fuzzed link [wall s]
BURST = 100  # fuzzed datagrams between two PINGs
SHORT_START = b"\xfd\xc8" + bytes(8)  # MAVLink 2 magic, payload length 200, 8 header bytes: 10 bytes
UNKNOWN_V1_ID = 3  # a message id the common dialect does not define
PER_LINK = re.compile(r"\(gcs (\d+), api (\d+), companion (\d+) datagrams")  # the exit line's bad packets per link


def _exit_counts(stderr_last_line: str) -> dict[str, int]:
    """The counters of the autopilot's exit line ("... 12 bad packets, 3 ignored from a second ...")."""
    return {
        name: int(n)
        for n, name in re.findall(r"(\d+) (bad packets|ignored|handler errors|telemetry errors)", stderr_last_line)
    }


SMALL_INTS = (0, 1, 2, 3, 4, 5, 6, 20, 21, 22, 176, 255, 300, 400, 511, 512)  # ids, modes, commands
SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 1e30, -1.0, 0.0, 1.0)


class FrameFuzzer:
    """Malformed and hostile MAVLink datagrams (module docstring), from a seeded generator.

    Hostile values are drawn like tests/test_sitl_autopilot.py's fuzz (NaN, inf, 1e30, small ids
    60 % of the time, else anything in the type's range), with Python's `random.Random` (cheap
    per draw, so that 100,000 frames take seconds)."""

    KINDS = ("hostile", "bit_flip", "cut", "random", "short_start", "good_then_partial", "v1_unknown", "batch")
    WEIGHTS = (0.35, 0.15, 0.15, 0.1, 0.1, 0.05, 0.05, 0.05)
    MALFORMED = KINDS[1:7]

    def __init__(self, seed: int, system_id: int = 255, component_id: int = 190):
        self.rng = random.Random(seed)
        self.mav = new_mavlink(component_id, system_id)
        self.malformed_count = 0  # datagrams of `frame()` that hold something that does not decode

    def _value(self, fieldtype: str):
        rng = self.rng
        if fieldtype in ("float", "double"):
            return rng.choice(SPECIAL_FLOATS) if rng.random() < 0.5 else rng.gauss(0.0, 100.0)
        lo, hi = MAVLINK_INT_RANGES[fieldtype]
        return min(max(rng.choice(SMALL_INTS), lo), hi) if rng.random() < 0.6 else rng.randint(lo, hi)

    def _values(self, fieldtype: str, length: int):
        if fieldtype == "char":
            return bytes(b & 0x7F for b in self.rng.randbytes(max(length, 1)))
        if length:
            return [self._value(fieldtype) for _ in range(length)]
        return self._value(fieldtype)

    def _bytes(self, n: int) -> bytes:
        return self.rng.randbytes(n)

    def _hostile(self) -> bytes:
        cls = getattr(M, f"MAVLink_{self.rng.choice(FUZZED).lower()}_message")
        for _ in range(5):  # pymavlink refuses to pack some values itself: draw again
            values = [self._values(t, n) for t, n in zip(cls.fieldtypes, cls.array_lengths, strict=False)]
            try:
                return cls(*values).pack(self.mav)
            except Exception:  # noqa: BLE001
                continue
        return self.mav.ping_encode(1, 1, 0, 0).pack(self.mav)

    def malformed(self, kind: str | None = None) -> bytes:
        """One datagram that holds something that does not decode (`kind`: one of MALFORMED)."""
        rng = self.rng
        kind = kind or rng.choice(self.MALFORMED)
        good = self._hostile()
        if kind == "bit_flip":  # any flipped bit after the magic byte changes the checksum (or the id)
            data = bytearray(good)
            data[rng.randrange(1, len(data))] ^= 1 << rng.randrange(8)
            return bytes(data)
        if kind == "cut":
            return good[: rng.randrange(1, len(good))]
        if kind == "random":
            return self._bytes(rng.randrange(1, 300))
        if kind == "short_start":
            return b"\xfd" + bytes([rng.randrange(20, 256)]) + self._bytes(8)
        if kind == "good_then_partial":
            return good + self._hostile()[: rng.randrange(1, 10)]
        if kind == "v1_unknown":  # a MAVLink 1 frame of a message id nobody knows, checksum made up
            payload = self._bytes(rng.randrange(0, 40))
            return bytes([0xFE, len(payload), 0, 255, 190, UNKNOWN_V1_ID]) + payload + self._bytes(2)
        raise ValueError(kind)

    def frame(self) -> bytes:
        """One fuzzed datagram of the KINDS mix (`malformed_count` counts the malformed ones)."""
        (kind,) = self.rng.choices(self.KINDS, weights=self.WEIGHTS)
        if kind == "hostile":
            return self._hostile()
        if kind == "batch":
            return b"".join(self._hostile() for _ in range(self.rng.randrange(2, 6)))
        self.malformed_count += 1
        return self.malformed(kind)


class LinkPeer:
    """The far end of one autopilot link: a reader thread stamps every HEARTBEAT on arrival
    (`heartbeats`, time.monotonic) and queues the other messages for `wait`."""

    def __init__(self, sock: socket.socket, peer, companion: bool = False):
        self.sock = sock
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.settimeout(0.05)
        self.peer = peer
        self.mav = new_mavlink(COMPANION_COMPONENT_ID, 1) if companion else new_mavlink(190, 255)
        self.heartbeats: list[float] = []
        self.system_id = 0  # the autopilot's MAVLink system (MAV_SYS_ID = 1 + instance), from its HEARTBEAT
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._peer_known = threading.Event()
        if peer is not None:
            self._peer_known.set()
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    @classmethod
    def listening(cls, port: int) -> LinkPeer:
        """Like QGC / MAVSDK: bound to the port the autopilot sends to; the peer is who talks."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", port))
        return cls(sock, None)

    @classmethod
    def sending(cls, port: int) -> LinkPeer:
        """Like a companion (component 191): from a free port to the autopilot's companion port."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        return cls(sock, ("127.0.0.1", port), companion=True)

    def _read(self) -> None:
        parser = new_mavlink()
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            arrived = time.monotonic()
            self.peer = addr
            self._peer_known.set()
            parser.buf, parser.buf_index = bytearray(), 0  # each datagram on its own
            for msg in parser.parse_buffer(data) or []:
                kind = msg.get_type()
                if kind == "HEARTBEAT":
                    self.system_id = msg.get_srcSystem()
                    self.heartbeats.append(arrived)
                elif kind != "BAD_DATA":
                    self._queue.put(msg)

    def wait(self, want, timeout: float):
        """The next queued message for which want(msg) holds (others are dropped), or None."""
        deadline = time.monotonic() + timeout
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                msg = self._queue.get(timeout=remaining)
            except queue.Empty:
                return None
            if want(msg):
                return msg
        return None

    def wait_heartbeat(self, timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        while not self.heartbeats and time.monotonic() < deadline:
            time.sleep(0.01)
        return bool(self.heartbeats) and self._peer_known.is_set()

    def drain(self) -> None:
        while True:
            try:
                self._queue.get_nowait()
            except queue.Empty:
                return

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.peer)

    def command(self, timeout: float = 1.0):
        """REQUEST_MESSAGE(AUTOPILOT_VERSION): (its COMMAND_ACK or None, the wall time to it [s])."""
        self.drain()
        start = time.monotonic()
        self.send(
            self.mav.command_long_encode(self.system_id, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0).pack(
                self.mav
            )
        )
        ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_REQUEST_MESSAGE, timeout)
        return ack, time.monotonic() - start

    def ping(self, seq: int, timeout: float = 5.0) -> bool:
        self.send(self.mav.ping_encode(seq, seq, 0, 0).pack(self.mav))
        return self.wait(lambda m: m.get_type() == "PING" and m.seq == seq and m.time_usec == seq, timeout) is not None

    def close(self) -> None:
        self._stop.set()
        self._reader.join(2)
        self.sock.close()


@pytest.fixture(scope="module")
def autopilot():
    proc = AutopilotProcess(INSTANCE, "--realtime")
    yield proc
    assert proc.stop() == 0, "".join(proc.stderr)


@pytest.fixture
def api(autopilot):
    peer = LinkPeer.listening(autopilot.api_port)
    assert peer.wait_heartbeat()
    yield peer
    peer.close()


def test_one_short_datagram_does_not_blind_the_api_link(api):
    """The issue's case: 10 bytes starting a frame of 200 payload bytes, then COMMAND_LONGs: all answered."""
    api.send(SHORT_START)
    for _ in range(4):
        ack, _ = api.command()
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    # the trap it avoids: a parser that carries its buffer across datagrams loses the commands
    mav, carried = new_mavlink(190, 255), new_mavlink()
    command = mav.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0).pack(mav)
    stream = [m for chunk in (SHORT_START, *[command] * 4) for m in carried.parse_buffer(chunk) or []]
    assert len(command) == 44 and [m.get_type() for m in stream] == []  # all four swallowed by the 212-byte claim


def test_a_thousand_malformed_datagrams_each_followed_by_a_command_answered_within_100_ms(api, autopilot):
    fuzzer = FrameFuzzer(seed=1000)
    latencies = []
    for trial in range(1000):
        api.send(fuzzer.malformed())
        ack, latency = api.command(timeout=1.0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"trial {trial}: no answer"
        latencies.append(latency)
    ms = np.asarray(latencies) * 1e3
    print(
        f"\nanswer after a malformed datagram, 1000 trials: p50 {np.median(ms):.2f} ms, p90 {np.percentile(ms, 90):.2f}"
        f" ms, p99 {np.percentile(ms, 99):.2f} ms, max {ms.max():.2f} ms"
    )
    assert ms.max() <= ANSWER_BUDGET_S * 1e3, f"slowest answer {ms.max():.1f} ms"
    assert autopilot.alive()


def _fuzz_link(autopilot: AutopilotProcess, link: str, frames: int, seed: int) -> dict:
    """Send `frames` fuzzed datagrams on one link (module docstring); returns what was measured."""
    if link == "companion":
        peer = LinkPeer.sending(autopilot.companion_port)
        peer.send(peer.mav.heartbeat_encode(18, 8, 0, 0, 4).pack(peer.mav))  # be the link's companion
    else:
        peer = LinkPeer.listening(autopilot.gcs_port if link == "gcs" else autopilot.api_port)
    try:
        assert peer.wait_heartbeat(), f"no HEARTBEAT on the {link} link"
        fuzzer = FrameFuzzer(seed)
        start = time.monotonic()
        for burst in range(math.ceil(frames / BURST)):
            datagrams = [fuzzer.frame() for _ in range(min(BURST, frames - burst * BURST))]
            for data in datagrams:
                peer.send(data)
            assert peer.ping(burst + 1), f"{link} link: no PING answer after {burst * BURST} frames"
        seconds = time.monotonic() - start
        time.sleep(1.5)  # the heartbeat that follows the last burst
        ack, _ = peer.command(timeout=2.0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"{link} link: no answer after the fuzz"
        beats = np.asarray([t for t in peer.heartbeats if t >= start])
        gaps = np.diff(np.r_[start, beats])
        return {
            "link": link,
            "frames": frames,
            "malformed": fuzzer.malformed_count,
            "seconds": seconds,
            "max_gap_s": float(gaps.max()),
            "beats": len(beats),
        }
    finally:
        peer.close()


def _fuzz_every_link(frames: int) -> list[dict]:
    other = AutopilotProcess(INSTANCE + 1, "--realtime")
    try:
        results = [_fuzz_link(other, link, frames, seed) for seed, link in enumerate(("gcs", "api", "companion"))]
        assert other.alive()
    finally:
        code = other.stop()
    assert code == 0, "".join(other.stderr)[-3000:]
    print("\n" + other.stderr[-1].strip())
    per_link = dict(zip(("gcs", "api", "companion"), map(int, PER_LINK.search(other.stderr[-1]).groups()), strict=True))
    for r in results:
        print(
            f"\n{r['link']} link: {r['frames']} fuzzed frames ({r['malformed']} malformed) in {r['seconds']:.1f} s, "
            f"{r['beats']} heartbeats, longest pause {r['max_gap_s']:.2f} s"
        )
        assert r["max_gap_s"] <= HEARTBEAT_GAP_S, r
        assert per_link[r["link"]] == r["malformed"], (r, other.stderr[-1])  # every one read and counted, once
    log_lines = [line for line in other.stderr if "link: bad packet" in line]
    seconds = sum(r["seconds"] for r in results)
    print(f"{len(log_lines)} bad-packet log lines for {3 * frames} fuzzed frames in {seconds:.0f} s of fuzzing")
    assert len(log_lines) <= 3 * (seconds + 3), f"{len(log_lines)} bad-packet lines in {seconds:.0f} s"
    return results


def test_fuzzed_frames_on_every_link_leave_the_heartbeats_and_the_commands_going():
    _fuzz_every_link(2_000)


@pytest.mark.slow
def test_a_hundred_thousand_fuzzed_frames_on_every_link_leave_the_heartbeats_and_the_commands_going():
    _fuzz_every_link(100_000)


def test_the_companion_link_keeps_its_companion_and_the_gcs_link_follows_its_last_sender():
    other = AutopilotProcess(INSTANCE + 2, "--realtime")
    first, second = LinkPeer.sending(other.companion_port), LinkPeer.sending(other.companion_port)
    gcs = Client("udpin", other.gcs_port)
    try:
        beat = first.mav.heartbeat_encode(18, 8, 0, 0, 4)
        first.send(beat.pack(first.mav))
        assert first.wait_heartbeat()  # the first is the companion
        for seq in range(3):  # a second companion while the first lives: ignored
            first.send(beat.pack(first.mav))
            assert not second.ping(100 + seq, timeout=0.5)
        assert first.ping(1)  # the first is still answered
        deadline = time.monotonic() + 3.5  # then the first falls silent for longer than 3 s: the second takes over
        while time.monotonic() < deadline:
            second.ping(200, timeout=0.2)
        assert second.ping(201, timeout=2.0)
        # the GCS link: a ground station that talks from another port is followed at once
        assert gcs.recv("HEARTBEAT", 10) is not None
        moved = Client("udpout", gcs.peer[1])
        moved.send(moved.mav.ping_encode(7, 7, 0, 0))
        assert moved.recv("PING", 3, lambda m: m.seq == 7) is not None
        assert moved.recv("HEARTBEAT", 3) is not None  # and everything goes there now
        moved.close()
    finally:
        for peer in (first, second):
            peer.close()
        gcs.close()
        code = other.stop()
    assert code == 0, "".join(other.stderr)[-3000:]
    assert _exit_counts(other.stderr[-1])["ignored"] >= 3, other.stderr[-1]
    assert any("companion link: ignored a second sender" in line for line in other.stderr)
