"""bridge.sitl.links.Link, the one UDP MAVLink link of the autopilot, the companion and the MAVLink
output: real sockets on the loopback, no mocks."""

from __future__ import annotations

import socket

import pytest

from bridge.errors import UserError
from bridge.sitl.companion import companion_link
from bridge.sitl.links import Link, parse_address
from bridge.sitl.protocol import AUTOPILOT_COMPONENT_ID, COMPANION_COMPONENT_ID, Endpoint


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
