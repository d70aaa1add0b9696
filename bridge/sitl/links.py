"""UDP MAVLink links: the autopilot's (PX4 style), the companion's, the MAVLink telemetry output's.

A `Link` is one UDP socket bound to a local address with one peer address:
- GCS and API links send to a configured remote (127.0.0.1:14550 for every instance,
  127.0.0.1:14540+I) from a fixed local port (18570+I, 14580+I) and switch the remote to whatever
  address talks back (as PX4 does: a ground station that answers from another port is followed).
- The companion link listens (local 127.0.0.1:14600+I) and has no remote until the companion
  speaks first.
- The companion's own link (`connected=True`) binds any free port and is connected to the
  autopilot's companion port: only the autopilot's datagrams arrive, the remote never changes.

Each link has its own pymavlink MAVLink 2 encoder (its own sequence numbers) and parser, its own
stream schedule (set by the caller) and counts what it could not parse: a bad packet (one that
does not decode, fails its checksum or ends inside a message) is counted and logged, never
raised, and the parser starts afresh on the next datagram.

Signing (opt-in per link, MAVLink 2): `enable_signing(secret_key, link_id)` signs what the link
sends and accepts only correctly signed messages (others are counted as bad packets). The key of a
passphrase is its SHA-256 (`signing_key`, as MAVProxy's `signing setup PASSPHRASE`). MAVSDK cannot
sign, so the API link and the companion link stay unsigned unless asked.

Addresses: `parse_address("udp://host:port")`, "udpout:host:port", "udpin:host:port", "host:port"
or ":port" all give (host, port); anything else is a `UserError` naming the option.
"""

from __future__ import annotations

import hashlib
import logging
import select
import socket
import time

from pymavlink.dialects.v20 import common as mavlink2

from bridge.errors import UserError
from bridge.sitl.protocol import AUTOPILOT_COMPONENT_ID, SYSTEM_ID, Endpoint, new_mavlink

LOG = logging.getLogger(__name__)
MAX_DATAGRAM = 65535
_PREFIXES = ("udp://", "udpout://", "udpin://", "udpout:", "udpin:", "udp:")


def parse_address(text: str, option: str, default_host: str = "127.0.0.1") -> Endpoint:
    """An `Endpoint` of an address argument; `UserError` naming `option` when it is not one."""
    raw = str(text).strip()
    body = raw
    for prefix in _PREFIXES:
        if body.startswith(prefix):
            body = body[len(prefix) :]
            break
    host, sep, port_text = body.rpartition(":")
    if not sep or ":" in host.strip("[]") or "/" in host:
        raise UserError(f"{option}: {raw!r} is not an address (expected HOST:PORT, e.g. udp://127.0.0.1:14550)")
    host = host.strip("[]") or default_host
    try:
        port = int(port_text)
    except ValueError:
        raise UserError(f"{option}: {raw!r}: port {port_text!r} is not a number") from None
    if not 0 < port < 65536:
        raise UserError(f"{option}: {raw!r}: port {port} outside 1..65535")
    try:
        socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        raise UserError(f"{option}: {raw!r}: host {host!r} unknown ({exc.strerror})") from None
    return Endpoint(host, port)


SIGNING_EPOCH = 1420070400  # 2015-01-01 UTC: MAVLink 2 signing timestamps count 10 us from here


def signing_key(passphrase: str) -> bytes:
    """The 32-byte MAVLink 2 secret key of a passphrase (SHA-256, as MAVProxy derives it)."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


class Link:
    """One UDP MAVLink link (see module docstring). `kind` names it in logs ("gcs", "api",
    "companion" on the autopilot, "autopilot" on the companion, ...).

    local: the address to bind (port 0: any free port); remote: the peer (None: whoever speaks
    first); option: the command-line option the addresses came from, for error messages;
    system_id: this end's MAVLink system (MAV_SYS_ID; 1 + instance by PX4's convention);
    component_id: this end's MAVLink component; connected: connect the socket
    to `remote` (only the peer's datagrams arrive, the remote never changes; the companion's link),
    otherwise the remote follows whoever talks (PX4's links).
    """

    def __init__(
        self,
        kind: str,
        local: Endpoint,
        remote: Endpoint | None,
        option: str = "",
        system_id: int = SYSTEM_ID,
        *,
        component_id: int = AUTOPILOT_COMPONENT_ID,
        connected: bool = False,
    ):
        if connected and remote is None:
            raise ValueError("a connected link needs a remote address")
        self.kind = kind
        self.local = local
        self.remote: tuple[str, int] | None = None if remote is None else (remote.host, remote.port)
        self.connected = connected
        self.mav = new_mavlink(component_id, system_id)
        self.parser = new_mavlink(component_id, system_id)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 0)
        try:
            self.sock.bind((local.host, local.port))
        except OSError as exc:
            self.sock.close()
            raise UserError(
                f"{option or kind}: cannot listen on {local} ({exc.strerror}; another autopilot on this instance?)"
            ) from None
        if connected:
            try:
                self.sock.connect(self.remote)
            except OSError as exc:
                self.sock.close()
                raise UserError(f"{option or kind}: cannot connect to {remote} ({exc.strerror or exc})") from None
        self.sock.setblocking(False)
        self.bad_packets = 0
        self.received = 0
        self.sent = 0
        self.send_errors = 0
        self.peer_seen = False
        self.schedule = None  # telemetry.StreamSchedule, set by the autopilot
        self.signed = False

    def enable_signing(self, secret_key: bytes, link_id: int) -> None:
        """Sign outgoing messages and reject unsigned or badly signed incoming ones."""
        if len(secret_key) != 32:
            raise ValueError("a MAVLink 2 signing key has 32 bytes")
        timestamp = int((max(time.time(), SIGNING_EPOCH) - SIGNING_EPOCH) * 100_000)
        for mav, outgoing in ((self.mav, True), (self.parser, False)):
            mav.signing.secret_key = secret_key
            mav.signing.sign_outgoing = outgoing
            mav.signing.link_id = int(link_id) & 0xFF
            mav.signing.timestamp = timestamp
            mav.signing.allow_unsigned_callback = None
        self.signed = True

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, msg) -> None:
        """Pack `msg` with this link's encoder and send it to the peer (dropped if there is none)."""
        if self.remote is None:
            return
        try:
            buf = msg.pack(self.mav)
        except Exception as exc:  # noqa: BLE001 - a bad value in one message must not stop the process
            self.send_errors += 1
            LOG.warning("%s link: cannot pack %s (%s)", self.kind, msg.get_type(), exc)
            return
        try:
            if self.connected:
                self.sock.send(buf)
            else:
                self.sock.sendto(buf, self.remote)
            self.sent += 1
        except OSError as exc:  # e.g. ECONNREFUSED from a previous datagram: the peer is not there yet
            self.send_errors += 1
            LOG.debug("%s link: send to %s failed (%s)", self.kind, self.remote, exc)

    def receive(self, timeout: float = 0.0) -> list:
        """The messages that arrive within `timeout` [s] (0: those waiting; all that are queued once
        one datagram arrived); bad data counted and logged, never raised.

        Each datagram is parsed on its own: one that does not decode, or ends inside a message (UDP
        datagrams do not continue each other), counts as a bad packet and leaves the parser empty
        for the next one."""
        out = []
        if timeout > 0.0:
            select.select([self.sock], [], [], timeout)
        while True:
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # ICMP port unreachable of an earlier send, on some systems
                LOG.debug("%s link: receive error %s", self.kind, exc)
                continue
            try:
                msgs = self.parser.parse_buffer(data) or []
            except Exception as exc:  # noqa: BLE001 - a bad packet never crashes the process
                self._bad(addr, str(exc))
                continue
            if self.parser.buf_len() > 0:
                self._bad(addr, "truncated message")
            good = []
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    self._bad(addr, getattr(msg, "reason", "?"), reset=False)
                else:
                    good.append(msg)
            if good:
                if self.remote != addr:
                    LOG.info("%s link: peer at %s:%d", self.kind, *addr)
                self.remote = addr
                self.peer_seen = True
                self.received += len(good)
                out.extend(good)
        return out

    def _bad(self, addr, reason: str, reset: bool = True) -> None:
        """Count a bad packet from addr; `reset`: drop what the parser holds of it."""
        self.bad_packets += 1
        LOG.warning("%s link: bad data from %s:%d (%s), %d so far", self.kind, *addr, reason, self.bad_packets)
        if reset:
            self.parser.buf = bytearray()
            self.parser.buf_index = 0
            self.parser.expected_length = mavlink2.HEADER_LEN_V1 + 2
            self.parser.have_prefix_error = False

    def close(self) -> None:
        self.sock.close()
