"""UDP MAVLink links of the autopilot, PX4 style.

A `Link` is one UDP socket bound to a local address with one peer address:
- GCS and API links send to a configured remote (127.0.0.1:14550 for every instance,
  127.0.0.1:14540+I) from a fixed local port (18570+I, 14580+I) and switch the remote to whatever
  address talks back (as PX4 does: a ground station that answers from another port is followed).
- The companion link listens (local 127.0.0.1:14600+I) and has no remote until the companion
  speaks first.

Each link has its own pymavlink MAVLink 2 encoder (its own sequence numbers) and parser, its own
stream schedule (set by the caller) and counts what it could not parse: a bad packet is counted
and logged, never raised.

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
import socket
import time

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
    if not sep:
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
    """One UDP MAVLink link (see module docstring). `kind` is "gcs", "api" or "companion"; it speaks
    as `system_id`, component 1."""

    def __init__(
        self, kind: str, local: Endpoint, remote: Endpoint | None, option: str = "", system_id: int = SYSTEM_ID
    ):
        self.kind = kind
        self.local = local
        self.remote: tuple[str, int] | None = None if remote is None else (remote.host, remote.port)
        self.mav = new_mavlink(AUTOPILOT_COMPONENT_ID, system_id)
        self.parser = new_mavlink(AUTOPILOT_COMPONENT_ID, system_id)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 0)
        try:
            self.sock.bind((local.host, local.port))
        except OSError as exc:
            self.sock.close()
            raise UserError(
                f"{option or kind}: cannot listen on {local} ({exc.strerror}; another autopilot on this instance?)"
            ) from None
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
        except Exception as exc:  # noqa: BLE001 - a bad value in one message must not stop the autopilot
            self.send_errors += 1
            LOG.warning("%s link: cannot pack %s (%s)", self.kind, msg.get_type(), exc)
            return
        try:
            self.sock.sendto(buf, self.remote)
            self.sent += 1
        except OSError as exc:  # e.g. ECONNREFUSED from a previous datagram: the peer is not there yet
            self.send_errors += 1
            LOG.debug("%s link: send to %s failed (%s)", self.kind, self.remote, exc)

    def receive(self) -> list:
        """All messages waiting on the socket (non-blocking); bad data counted and logged."""
        out = []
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
            except Exception as exc:  # noqa: BLE001 - a bad packet never crashes the autopilot
                self.bad_packets += 1
                LOG.warning("%s link: bad packet from %s:%d (%s), %d so far", self.kind, *addr, exc, self.bad_packets)
                continue
            good = []
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    self.bad_packets += 1
                    LOG.warning(
                        "%s link: bad data from %s:%d (%s), %d so far",
                        self.kind,
                        *addr,
                        getattr(msg, "reason", "?"),
                        self.bad_packets,
                    )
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

    def close(self) -> None:
        self.sock.close()
