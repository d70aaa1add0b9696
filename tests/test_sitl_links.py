"""bridge.sitl.links.Link, the one UDP MAVLink link of the autopilot, the companion and the MAVLink
output: real sockets on the loopback, no mocks."""

from __future__ import annotations

import re
import socket

import pytest

from bridge.errors import UserError
from bridge.sitl.companion import companion_link
from bridge.sitl.links import Link, parse_address
from bridge.sitl.protocol import AUTOPILOT_COMPONENT_ID, COMPANION_COMPONENT_ID, Endpoint, new_mavlink


def _receive(link: Link, n: int, timeout: float = 2.0) -> list:
    out = []
    for _ in range(20):
        out += link.receive(timeout / 20)
        if len(out) >= n:
            break
    return out


@pytest.fixture
def pair():
    """An autopilot-style companion link (bound, no remote) and the companion's connected link."""
    autopilot = Link("companion", Endpoint("127.0.0.1", 0), None, "--companion-url")
    port = autopilot.sock.getsockname()[1]
    companion = companion_link(f"udpout:127.0.0.1:{port}")
    yield autopilot, companion
    autopilot.close()
    companion.close()


def test_connected_and_bound_links_talk_both_ways(pair):
    autopilot, companion = pair
    autopilot.send(autopilot.mav.heartbeat_encode(18, 8, 0, 0, 4))  # no remote yet: dropped
    assert autopilot.sent == 0
    companion.send(companion.mav.heartbeat_encode(18, 8, 0, 0, 4))
    (beat,) = _receive(autopilot, 1)
    assert beat.get_type() == "HEARTBEAT" and beat.get_srcComponent() == COMPANION_COMPONENT_ID
    assert autopilot.peer_seen and autopilot.remote == companion.sock.getsockname()  # followed the talker
    autopilot.send(autopilot.mav.ping_encode(42, 7, 1, COMPANION_COMPONENT_ID))
    (ping,) = _receive(companion, 1)
    assert (ping.time_usec, ping.seq, ping.get_srcComponent()) == (42, 7, AUTOPILOT_COMPONENT_ID)
    assert autopilot.received == companion.received == 1 and autopilot.bad_packets == companion.bad_packets == 0


def test_connected_link_hears_only_its_peer(pair):
    autopilot, companion = pair
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        stranger.bind(("127.0.0.1", 0))
        stranger.sendto(autopilot.mav.ping_encode(1, 1, 0, 0).pack(autopilot.mav), companion.sock.getsockname())
        assert companion.receive(0.2) == []
        assert companion.remote == autopilot.sock.getsockname()
    finally:
        stranger.close()


def test_a_truncated_datagram_is_one_bad_packet_and_the_next_one_parses(pair):
    autopilot, companion = pair
    good = companion.mav.ping_encode(5, 3, 0, 0).pack(companion.mav)
    companion.sock.send(good[: len(good) // 2])  # ends inside a message
    companion.sock.send(b"\xfd\x09garbage-not-mavlink")
    companion.sock.send(companion.mav.ping_encode(6, 4, 0, 0).pack(companion.mav))
    msgs = _receive(autopilot, 1)
    assert [(m.get_type(), m.time_usec, m.seq) for m in msgs] == [("PING", 6, 4)]
    assert autopilot.bad_packets == 2  # each bad datagram once; the parser started afresh after each


@pytest.mark.parametrize(
    "text, needle",
    [
        ("tcp:127.0.0.1:5760", "is not an address (expected HOST:PORT"),
        ("udp://127.0.0.1", "is not an address"),
        ("udpout:127.0.0.1:x", "port 'x' is not a number"),
        ("udpout:127.0.0.1:0", "port 0 outside 1..65535"),
        ("udpout:no-such-host.invalid:5", "host 'no-such-host.invalid' unknown"),
    ],
)
def test_bad_addresses_name_the_option(text, needle):
    with pytest.raises(UserError, match="--connect: ") as info:
        parse_address(text, "--connect")
    assert needle in str(info.value) and "\n" not in str(info.value)


def test_address_forms():
    for text in ("udp://127.0.0.1:14550", "udpout:127.0.0.1:14550", "udpin:127.0.0.1:14550", "127.0.0.1:14550"):
        assert parse_address(text, "--x") == Endpoint("127.0.0.1", 14550)
    assert parse_address(":14550", "--x") == Endpoint("127.0.0.1", 14550)


def _sender() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    return sock


def test_a_kept_companion_ignores_and_counts_a_second_sender_until_it_falls_silent():
    """The autopilot's companion link (keep_peer): the first good sender is the companion; a second
    one is ignored and counted while the companion is alive, and takes over once it was silent for
    peer_timeout_s (a restarted companion comes from a new port)."""
    import time

    link = Link("companion", Endpoint("127.0.0.1", 0), None, keep_peer=True, peer_timeout_s=0.4)
    first, second = _sender(), _sender()
    port = link.sock.getsockname()[1]
    mav = link.mav
    try:
        first.sendto(mav.ping_encode(1, 1, 0, 0).pack(mav), ("127.0.0.1", port))
        assert [m.seq for m in _receive(link, 1)] == [1] and link.remote == first.getsockname()
        second.sendto(mav.ping_encode(2, 2, 0, 0).pack(mav), ("127.0.0.1", port))
        second.sendto(b"\xfd\x09garbage", ("127.0.0.1", port))  # a bad packet is a bad packet, whoever sends it
        assert link.receive(0.3) == [] and link.remote == first.getsockname()
        assert (link.foreign_packets, link.bad_packets) == (1, 1)
        time.sleep(0.5)  # the companion is silent longer than peer_timeout_s
        second.sendto(mav.ping_encode(3, 3, 0, 0).pack(mav), ("127.0.0.1", port))
        assert [m.seq for m in _receive(link, 1)] == [3] and link.remote == second.getsockname()
        first.sendto(mav.ping_encode(4, 4, 0, 0).pack(mav), ("127.0.0.1", port))  # the old one is now the stranger
        assert link.receive(0.3) == [] and link.foreign_packets == 2
    finally:
        for s in (first, second):
            s.close()
        link.close()


def test_a_gcs_link_follows_the_sender_of_the_last_good_message():
    link = Link("gcs", Endpoint("127.0.0.1", 0), Endpoint("127.0.0.1", 9))
    first, second = _sender(), _sender()
    port = link.sock.getsockname()[1]
    try:
        second.sendto(b"\xfe\x05garbage", ("127.0.0.1", port))  # garbage never moves the peer
        assert link.receive(0.3) == [] and link.remote == ("127.0.0.1", 9)
        for sock in (first, second, first):
            sock.sendto(link.mav.ping_encode(1, 1, 0, 0).pack(link.mav), ("127.0.0.1", port))
            assert len(_receive(link, 1)) == 1 and link.remote == sock.getsockname()
        assert link.foreign_packets == 0
    finally:
        for s in (first, second):
            s.close()
        link.close()


def test_on_a_signed_companion_link_a_correctly_signed_sender_takes_it_at_once():
    """Signing says otherwise: a second sender holding the key proves itself and becomes the peer."""
    from bridge.sitl.links import signing_key

    key = signing_key("robust")
    link = Link("companion", Endpoint("127.0.0.1", 0), None, keep_peer=True, peer_timeout_s=60.0)
    link.enable_signing(key, 2)
    port = link.sock.getsockname()[1]
    senders = []
    try:
        for seq in (1, 2):
            peer = Link("autopilot", Endpoint("127.0.0.1", 0), Endpoint("127.0.0.1", port), connected=True)
            peer.enable_signing(key, 2)
            senders.append(peer)
            peer.send(peer.mav.ping_encode(seq, seq, 0, 0))
            assert [m.seq for m in _receive(link, 1)] == [seq] and link.remote == peer.sock.getsockname()
        unsigned = _sender()
        unsigned.sendto(link.parser.ping_encode(3, 3, 0, 0).pack(new_mavlink()), ("127.0.0.1", port))
        assert link.receive(0.3) == [] and link.bad_packets == 1  # not signed: a bad packet on a signed link
        unsigned.close()
    finally:
        for peer in senders:
            peer.close()
        link.close()


def test_bad_packets_are_one_log_line_per_second_per_link_with_the_count(pair, caplog):
    """300 bad datagrams within a fraction of a second: the first is logged at once, the rest are
    one line with their count once the second is over (on the next receive), not 300 lines."""
    import logging
    import time

    autopilot, companion = pair
    with caplog.at_level(logging.WARNING, logger="bridge.sitl.links"):
        start = time.monotonic()
        for k in range(300):
            companion.sock.send(b"\xfd\xc8" + bytes(8))  # a MAVLink 2 start claiming 200 bytes, 10 bytes long
            if k % 50 == 49:
                autopilot.receive(0.05)
        autopilot.receive(0.05)
        assert time.monotonic() - start < 1.0, "too slow to test the one-second window on this machine"
        assert autopilot.bad_packets == 300
        lines = [r.getMessage() for r in caplog.records]
        host, port = companion.sock.getsockname()
        assert lines == [
            f"companion link: bad packet from {host}:{port} (ends inside a message (10 bytes left)); 1 so far"
        ]
        time.sleep(1.0 - (time.monotonic() - start) + 0.05)
        autopilot.receive()
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2 and re.match(
        r"companion link: bad packet: 299 in the last 1\.\d s \(the last from ", lines[1]
    )
    assert lines[1].endswith("; 300 so far"), lines


def test_a_flood_is_read_a_bounded_number_of_datagrams_at_a_time(pair):
    autopilot, companion = pair
    for k in range(100):
        companion.send(companion.mav.ping_encode(k, k, 0, 0))
    import time

    time.sleep(0.2)
    first = autopilot.receive()
    assert len(first) == autopilot.max_datagrams == 64
    assert [m.seq for m in first + autopilot.receive()] == list(range(100))  # the rest on the next call, in order


def test_an_oversized_datagram_is_one_bad_packet_without_being_parsed(pair):
    from bridge.sitl.links import MAX_PARSED_BYTES

    autopilot, companion = pair
    good = companion.mav.ping_encode(1, 1, 0, 0).pack(companion.mav)
    companion.sock.send(good * (MAX_PARSED_BYTES // len(good) + 1))  # valid frames, but too many for one datagram
    companion.send(companion.mav.ping_encode(2, 2, 0, 0))
    assert [m.seq for m in _receive(autopilot, 1)] == [2] and autopilot.bad_packets == 1
