"""UDP MAVLink links: the autopilot's (PX4 style), the companion's, the MAVLink telemetry output's.

A `Link` is one UDP socket bound to a local address with one peer address (`remote`).

Who is the peer (the rule per link):
- GCS link (autopilot, local 18570+I, first remote 127.0.0.1:14550 for every instance) and API
  link (local 14580+I, first remote 127.0.0.1:14540+I): the peer is WHOEVER SENT THE LAST GOOD MESSAGE (as PX4 does: a
  ground station or a MAVSDK script that answers from another port, or restarts on a new one, is
  followed at once). "Good" means it decoded with a valid checksum (and a valid signature on a
  signed link); a datagram that holds nothing good never moves the peer, so garbage from a
  stranger cannot steal the link, but any sender of a valid message can.
- Companion link (autopilot, local 127.0.0.1:14600+I, `keep_peer=True`): no peer until the first
  good message; from then on the link KEEPS ITS COMPANION: good messages from another address are
  ignored (not handled) and counted in `foreign_packets`, until the companion has been silent
  for `peer_timeout_s` (COMPANION_TIMEOUT_S, 3 s of wall time: the autopilot's own "companion
  lost"); then the next good sender becomes the companion (a restarted companion binds a new
  port). Signing says otherwise: on a signed link a correctly signed message proves its sender
  holds the key, so it takes the link at once.
- The companion's own link (`connected=True`, component 191) binds any free port and is connected
  to the autopilot's companion port: the kernel delivers only the autopilot's datagrams, and the
  remote never changes.
- The MAVLink telemetry output (`tiltrotor replay --to-mavlink`) is a GCS-style link.

Each datagram is parsed on its own (UDP datagrams do not continue each other): one that does not
decode, fails its checksum, ends inside a message or holds a message of an id the common dialect
does not define (pymavlink then returns it undecoded: its checksum cannot be checked without the
message's CRC_EXTRA, so any garbage starting with a magic byte would pass) is ONE bad packet, and the parser starts afresh
on the next datagram, so a short datagram that starts a long frame cannot swallow the valid ones
after it. Datagrams longer than MAX_PARSED_BYTES (14 full MAVLink 2 frames) are bad packets without
being parsed, and one `receive()` reads at most `max_datagrams` datagrams, so a flood cannot hold
the caller's loop (its heartbeats go on); the socket asks for a 1 MiB receive buffer
(RECEIVE_BUFFER_BYTES; the kernel drops what overflows it).

Each link has its own pymavlink MAVLink 2 encoder (its own sequence numbers) and parser, its own
stream schedule (set by the caller) and counters (`received`, `bad_packets`, `foreign_packets`,
`sent`, `send_errors`). Bad packets are never raised and are logged at most once per second per
link, with the count (`bridge.failures.RateLimitedLog`): the first at once, then one line with how
many came in that second.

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
from bridge.failures import RateLimitedLog
from bridge.sitl.protocol import AUTOPILOT_COMPONENT_ID, COMPANION_TIMEOUT_S, SYSTEM_ID, Endpoint, new_mavlink

LOG = logging.getLogger(__name__)
MAX_DATAGRAM = 65535
MAX_FRAME_BYTES = 280  # the longest MAVLink 2 frame: 10 header + 255 payload + 2 CRC + 13 signature
MAX_PARSED_BYTES = 14 * MAX_FRAME_BYTES  # longer datagrams are bad packets, not parsed (3,920 bytes)
MAX_DATAGRAMS_PER_RECEIVE = 64  # one receive() call reads at most this many datagrams
BAD_PACKET_LOG_INTERVAL_S = 1.0  # at most one bad-packet line per link per this wall time [s]
RECEIVE_BUFFER_BYTES = 1 << 20  # asked of the kernel for each link's socket (it caps it at net.core.rmem_max)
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
    to `remote` (only the peer's datagrams arrive, the remote never changes; the companion's link);
    keep_peer: keep the first peer while it is alive (`peer_timeout_s` [wall s] since its last good
    message), ignoring and counting other senders (the autopilot's companion link); otherwise the
    remote follows the sender of the last good message (PX4's GCS and API links);
    max_datagrams: the most datagrams one `receive()` reads.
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
        keep_peer: bool = False,
        peer_timeout_s: float = COMPANION_TIMEOUT_S,
        max_datagrams: int = MAX_DATAGRAMS_PER_RECEIVE,
    ):
        if connected and remote is None:
            raise ValueError("a connected link needs a remote address")
        self.kind = kind
        self.local = local
        self.remote: tuple[str, int] | None = None if remote is None else (remote.host, remote.port)
        self.connected = connected
        self.keep_peer = keep_peer
        self.peer_timeout_s = float(peer_timeout_s)
        self.max_datagrams = int(max_datagrams)
        self.mav = new_mavlink(component_id, system_id)
        self.parser = new_mavlink(component_id, system_id)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 0)
        try:  # a burst (a mission upload, a fuzzer) waits in the kernel instead of being dropped
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        except OSError:
            pass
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
        self.bad_packets = 0  # datagrams that held something that did not decode
        self.foreign_packets = 0  # good datagrams from another sender than the kept peer (keep_peer)
        self.received = 0  # good messages
        self.sent = 0
        self.send_errors = 0
        self.peer_seen = False
        self.last_good_wall = -float("inf")  # time.monotonic() of the peer's last good message
        self.schedule = None  # telemetry.StreamSchedule, set by the autopilot
        self.signed = False
        self._bad_log = RateLimitedLog(LOG, f"{kind} link: bad packet", interval_s=BAD_PACKET_LOG_INTERVAL_S)
        self._foreign_log = RateLimitedLog(
            LOG, f"{kind} link: ignored a second sender", interval_s=BAD_PACKET_LOG_INTERVAL_S
        )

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
        """The good messages of the datagrams that arrive within `timeout` [s] (0: those waiting),
        at most `max_datagrams` datagrams per call (the rest wait for the next call); bad data
        counted and logged (rate-limited), never raised. Each datagram is parsed on its own (module
        docstring); messages from a second sender on a `keep_peer` link are dropped and counted."""
        out = []
        self._bad_log.flush(force=False)  # a pending count goes out once its second is over
        self._foreign_log.flush(force=False)
        if timeout > 0.0:
            select.select([self.sock], [], [], timeout)
        for _ in range(self.max_datagrams):
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # ICMP port unreachable of an earlier send, on some systems
                LOG.debug("%s link: receive error %s", self.kind, exc)
                continue
            good = self._parse(data, addr)
            if not good:
                continue
            if not self._accept_sender(addr):
                self.foreign_packets += 1
                self._foreign_log.event(f"from {addr[0]}:{addr[1]} (the peer is {self.remote[0]}:{self.remote[1]})")
                continue
            if self.remote != addr:
                LOG.info("%s link: peer at %s:%d", self.kind, *addr)
            self.remote = addr
            self.peer_seen = True
            self.last_good_wall = time.monotonic()
            self.received += len(good)
            out.extend(good)
        return out

    def _parse(self, data: bytes, addr) -> list:
        """The good messages of one datagram; anything else in it makes it one bad packet."""
        if len(data) > MAX_PARSED_BYTES:
            self._bad(addr, f"{len(data)}-byte datagram, longer than {MAX_PARSED_BYTES} bytes")
            return []
        try:
            msgs = self.parser.parse_buffer(data) or []
        except Exception as exc:  # noqa: BLE001 - a bad packet never crashes the process
            self._bad(addr, str(exc) or type(exc).__name__)
            return []
        good = [m for m in msgs if m.get_type() != "BAD_DATA" and not isinstance(m, mavlink2.MAVLink_unknown)]
        if self.parser.buf_len() > 0:
            self._bad(addr, f"ends inside a message ({self.parser.buf_len()} bytes left)")
        elif len(good) < len(msgs):
            bad = next(m for m in msgs if m not in good)
            if isinstance(bad, mavlink2.MAVLink_unknown):
                self._bad(addr, f"message id {bad.get_msgId()} unknown, its checksum cannot be checked")
            else:
                self._bad(addr, getattr(bad, "reason", "?"))
        return good

    def _accept_sender(self, addr) -> bool:
        """Whether good messages from `addr` are handled (the peer rule of the module docstring)."""
        if not self.keep_peer or self.remote is None or addr == self.remote or self.signed:
            return True
        return time.monotonic() - self.last_good_wall > self.peer_timeout_s

    def _bad(self, addr, reason: str) -> None:
        """Count one bad datagram from addr, log it (rate-limited) and empty the parser."""
        self.bad_packets += 1
        self._bad_log.event(f"from {addr[0]}:{addr[1]} ({reason})")
        self.parser.buf = bytearray()
        self.parser.buf_index = 0
        self.parser.expected_length = mavlink2.HEADER_LEN_V1 + 2
        self.parser.have_prefix_error = False

    def close(self) -> None:
        self._bad_log.flush()
        self._foreign_log.flush()
        self.sock.close()
