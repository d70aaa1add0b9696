"""A small pymavlink client for the SITL tests: MAVLink 2, common dialect, no environment variables.

`Client("udpin", port)` listens like QGC/MAVSDK on 127.0.0.1:port and answers to whoever talked;
`Client("udpout", port)` sends to 127.0.0.1:port (as a companion does). Like a ground station it
addresses the autopilot by the system id of the first autopilot HEARTBEAT (component 1) it received
(`target_system`, 1 until then), so it follows MAV_SYS_ID = 1 + instance.
"""

from __future__ import annotations

import socket
import time

from bridge.sitl.protocol import new_mavlink

# the values a MAVLink integer field can carry, for fuzzing (64-bit ones held to +-2**62: numpy's integers)
MAVLINK_INT_RANGES = {
    "uint8_t": (0, 255),
    "int8_t": (-128, 127),
    "uint16_t": (0, 65535),
    "int16_t": (-32768, 32767),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**62),
    "int64_t": (-(2**62), 2**62),
}


class Client:
    def __init__(self, mode: str, port: int, system_id: int = 255, component_id: int = 190):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if mode == "udpin":
            self.sock.bind(("127.0.0.1", port))
            self.peer = None
        else:
            self.sock.bind(("127.0.0.1", 0))
            self.peer = ("127.0.0.1", port)
        self.mav = new_mavlink(component_id, system_id)
        self.parser = new_mavlink(component_id, system_id)
        self._queue: list = []
        self.target_system = 1
        self._target_known = False
        self.peers: set = set()  # every address heard from (one per vehicle on a shared GCS port)

    def close(self) -> None:
        self.sock.close()

    def send(self, msg) -> None:
        assert self.peer is not None, "no peer yet: receive something first"
        self.sock.sendto(msg.pack(self.mav), self.peer)

    def send_to_all(self, msg) -> None:
        """Send to every address heard from, as QGroundControl's UDP link writes to all its targets."""
        data = msg.pack(self.mav)
        for peer in self.peers:
            self.sock.sendto(data, peer)

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.peer)

    def _fill(self, timeout: float) -> None:
        self.sock.settimeout(max(timeout, 1e-3))
        try:
            data, addr = self.sock.recvfrom(65535)
        except TimeoutError:
            return
        self.peer = addr
        self.peers.add(addr)
        msgs = [m for m in (self.parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        for m in msgs:
            if not self._target_known and m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.target_system, self._target_known = m.get_srcSystem(), True
        self._queue.extend(msgs)

    def recv(self, types=None, timeout: float = 5.0, condition=None):
        """The next message of `types` (a name or a tuple) satisfying `condition`, else None."""
        if isinstance(types, str):
            types = (types,)
        deadline = time.monotonic() + timeout
        while True:
            while self._queue:
                msg = self._queue.pop(0)
                if (types is None or msg.get_type() in types) and (condition is None or condition(msg)):
                    return msg
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._fill(remaining)

    def drain(self) -> None:
        self._queue.clear()
        self.sock.settimeout(0.0)
        try:
            while True:
                self.sock.recvfrom(65535)
        except (BlockingIOError, OSError):
            pass

    def command(self, command: int, *params: float, timeout: float = 3.0, use_int: bool = False):
        """Send COMMAND_LONG (or COMMAND_INT) to the autopilot (target_system/1) and return its COMMAND_ACK."""
        p = list(params) + [0.0] * (7 - len(params))
        self.drain()  # a socket left unread overflows and would drop the ACK
        if use_int:
            self.send(
                self.mav.command_int_encode(
                    self.target_system, 1, 0, command, 0, 0, p[0], p[1], p[2], p[3], int(p[4]), int(p[5]), p[6]
                )
            )
        else:
            self.send(self.mav.command_long_encode(self.target_system, 1, command, 0, *p))
        return self.recv("COMMAND_ACK", timeout, lambda m: m.command == command)


def statustext(client: Client, timeout: float = 3.0) -> str | None:
    """The next STATUSTEXT's full text, its MAVLink 2 chunks (same id, chunk_seq 0, 1, ...) joined."""
    first = client.recv("STATUSTEXT", timeout)
    if first is None:
        return None
    parts = [first.text]
    if first.id == 0:
        return first.text
    while len(parts[-1].encode()) >= 50:
        chunk = client.recv("STATUSTEXT", timeout, lambda m: m.id == first.id)
        assert chunk is not None and chunk.chunk_seq == len(parts), "STATUSTEXT chunks out of order"
        parts.append(chunk.text)
    return "".join(parts)
