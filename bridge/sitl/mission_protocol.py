"""The MAVLink mission protocol (INT) for missions, geofences and rally points.

One `MissionServer` keeps the three lists (mission_type 0 MAV_MISSION_TYPE_MISSION, 1 FENCE,
2 RALLY) and runs transactions per link:

    upload:   MISSION_COUNT -> MISSION_REQUEST_INT(0) -> MISSION_ITEM_INT(0) -> ... -> MISSION_ACK
    download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT(k) -> MISSION_ITEM_INT(k)
              ... -> MISSION_ACK (from the client)
    clear:    MISSION_CLEAR_ALL -> MISSION_ACK;  MISSION_COUNT(0) is an upload of nothing
    current:  MISSION_SET_CURRENT(seq) -> MISSION_CURRENT

The legacy float messages MISSION_ITEM / MISSION_REQUEST are served too (MAVProxy's `wp` module
may use them); items are stored in the INT form (lat/lon in degE7).

An upload is offered to `validate(mission_type, items) -> str | None` before it replaces the
stored list; a reason refuses it with MISSION_ACK MAV_MISSION_INVALID (the caller also sends a
STATUSTEXT). The autopilot uses this to turn a mission into the reference and fences into
obstacles, so an upload that does not convert is refused, not silently stored. Upload transactions
time out after `UPLOAD_TIMEOUT_S` of wall time without the next item (then the old list stays);
missing items are requested again every `RETRY_S`.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink2

from bridge.sitl.mission_reference import MissionItem
from bridge.sitl.protocol import SYSTEM_ID

LOG = logging.getLogger(__name__)
M = mavlink2
MISSION_TYPES = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY)
TYPE_NAMES = {
    M.MAV_MISSION_TYPE_MISSION: "mission",
    M.MAV_MISSION_TYPE_FENCE: "fence",
    M.MAV_MISSION_TYPE_RALLY: "rally",
}
UPLOAD_TIMEOUT_S = 5.0
RETRY_S = 0.25
MAX_ITEMS = 1000


@dataclasses.dataclass
class _Upload:
    mission_type: int
    count: int
    items: list
    source: tuple[int, int]  # (system, component) of the client
    last_activity: float
    last_request: float


class MissionServer:
    """Stored lists and the per-link transactions; `handle(link, msg)` answers on `link`."""

    def __init__(
        self,
        validate: Callable[[int, tuple[MissionItem, ...]], str | None] | None = None,
        on_set_current: Callable[[int], bool] | None = None,
        on_rejected: Callable[[str], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        mission_state: Callable[[], int] | None = None,
        system_id: int = SYSTEM_ID,
    ):
        self.system_id = int(system_id)  # messages for other systems are ignored (a shared GCS port)
        self.lists: dict[int, tuple[MissionItem, ...]] = {t: () for t in MISSION_TYPES}
        self.validate = validate
        self.on_set_current = on_set_current
        self.on_rejected = on_rejected
        self.clock = clock
        self.mission_state = mission_state  # the MISSION_STATE_* of the flight logic, for MISSION_CURRENT
        self.current = 0
        self._uploads: dict[int, _Upload] = {}  # by id(link)

    HANDLED = (
        "MISSION_COUNT",
        "MISSION_ITEM_INT",
        "MISSION_ITEM",
        "MISSION_REQUEST_LIST",
        "MISSION_REQUEST_INT",
        "MISSION_REQUEST",
        "MISSION_CLEAR_ALL",
        "MISSION_SET_CURRENT",
        "MISSION_ACK",
    )

    def set_list(self, mission_type: int, items: tuple[MissionItem, ...]) -> None:
        """Store a list without the protocol (the `--mission FILE` at start-up)."""
        self.lists[mission_type] = tuple(
            dataclasses.replace(it, seq=k, mission_type=mission_type) for k, it in enumerate(items)
        )

    def handle(self, link, msg) -> None:
        kind = msg.get_type()
        if kind not in self.HANDLED:
            return
        if getattr(msg, "target_system", self.system_id) not in (0, self.system_id):
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = int(getattr(msg, "mission_type", 0))
        if kind != "MISSION_SET_CURRENT" and kind != "MISSION_ACK" and mission_type not in MISSION_TYPES:
            if kind == "MISSION_CLEAR_ALL" and mission_type == M.MAV_MISSION_TYPE_ALL:
                for t in MISSION_TYPES:
                    self._store(t, ())
                link.send(link.mav.mission_ack_encode(*src, M.MAV_MISSION_ACCEPTED, mission_type))
                return
            link.send(link.mav.mission_ack_encode(*src, M.MAV_MISSION_UNSUPPORTED, mission_type))
            return
        getattr(self, "_" + kind.lower())(link, msg, src, mission_type)

    def poll(self, link) -> None:
        """Re-request a missing item, or drop a stalled upload (call regularly)."""
        up = self._uploads.get(id(link))
        if up is None:
            return
        now = self.clock()
        if now - up.last_activity > UPLOAD_TIMEOUT_S:
            LOG.warning(
                "%s link: %s upload timed out at item %d of %d",
                link.kind,
                TYPE_NAMES[up.mission_type],
                len(up.items),
                up.count,
            )
            del self._uploads[id(link)]
            link.send(link.mav.mission_ack_encode(*up.source, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type))
        elif now - up.last_request > RETRY_S:
            self._request(link, up)

    # ------------------------------------------------------------------ upload
    def _request(self, link, up: _Upload) -> None:
        up.last_request = self.clock()
        link.send(link.mav.mission_request_int_encode(*up.source, len(up.items), up.mission_type))

    def _mission_count(self, link, msg, src, mission_type):
        count = int(msg.count)
        if count == 0:
            self._uploads.pop(id(link), None)
            self._finish(link, src, mission_type, ())
            return
        if count > MAX_ITEMS:
            link.send(link.mav.mission_ack_encode(*src, M.MAV_MISSION_NO_SPACE, mission_type))
            return
        now = self.clock()
        up = _Upload(mission_type, count, [], src, now, now)
        self._uploads[id(link)] = up
        self._request(link, up)

    def _mission_item_int(self, link, msg, src, mission_type):
        up = self._uploads.get(id(link))
        if up is None or up.mission_type != mission_type:
            LOG.debug("%s link: MISSION_ITEM seq %d outside an upload, ignored", link.kind, msg.seq)
            return
        if msg.seq != len(up.items):  # a repeat of an earlier item, or one ahead: ask for the right one
            self._request(link, up)
            return
        up.items.append(MissionItem.of(msg))
        up.last_activity = self.clock()
        if len(up.items) < up.count:
            self._request(link, up)
            return
        del self._uploads[id(link)]
        self._finish(link, src, mission_type, tuple(up.items))

    _mission_item = _mission_item_int

    def _finish(self, link, src, mission_type, items):
        reason = self.validate(mission_type, items) if self.validate is not None else None
        if reason:
            LOG.warning("%s upload refused: %s", TYPE_NAMES[mission_type], reason)
            if self.on_rejected is not None:
                self.on_rejected(f"{TYPE_NAMES[mission_type]} refused: {reason}")
            link.send(link.mav.mission_ack_encode(*src, M.MAV_MISSION_INVALID, mission_type))
            return
        self._store(mission_type, items)
        link.send(link.mav.mission_ack_encode(*src, M.MAV_MISSION_ACCEPTED, mission_type))

    def _store(self, mission_type, items):
        self.set_list(mission_type, items)
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            self.current = 0

    # ------------------------------------------------------------------ download, clear, current
    def _mission_request_list(self, link, msg, src, mission_type):
        link.send(link.mav.mission_count_encode(*src, len(self.lists[mission_type]), mission_type))

    def _send_item(self, link, msg, src, mission_type, legacy):
        items = self.lists[mission_type]
        if not 0 <= msg.seq < len(items):
            link.send(link.mav.mission_ack_encode(*src, M.MAV_MISSION_INVALID_SEQUENCE, mission_type))
            return
        item = items[msg.seq]
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            item = dataclasses.replace(item, current=int(msg.seq == self.current))
        link.send(item.encode(link.mav, *src, legacy=legacy))

    def _mission_request_int(self, link, msg, src, mission_type):
        self._send_item(link, msg, src, mission_type, legacy=False)

    def _mission_request(self, link, msg, src, mission_type):
        self._send_item(link, msg, src, mission_type, legacy=True)

    def _mission_clear_all(self, link, msg, src, mission_type):
        self._uploads.pop(id(link), None)
        reason = self.validate(mission_type, ()) if self.validate is not None else None
        if reason:
            if self.on_rejected is not None:
                self.on_rejected(f"{TYPE_NAMES[mission_type]} clear refused: {reason}")
            link.send(link.mav.mission_ack_encode(*src, M.MAV_MISSION_DENIED, mission_type))
            return
        self._store(mission_type, ())
        link.send(link.mav.mission_ack_encode(*src, M.MAV_MISSION_ACCEPTED, mission_type))

    def _mission_set_current(self, link, msg, src, mission_type):
        seq = int(msg.seq)
        n = len(self.lists[M.MAV_MISSION_TYPE_MISSION])
        if 0 <= seq < n and (self.on_set_current is None or self.on_set_current(seq)):
            self.current = seq
        if self.mission_state is not None:
            state = self.mission_state()
        else:
            state = M.MISSION_STATE_NO_MISSION if n == 0 else M.MISSION_STATE_NOT_STARTED
        link.send(self.mission_current(link.mav, state))

    def _mission_ack(self, link, msg, src, mission_type):
        LOG.debug(
            "%s link: client acknowledged the %s download (%d)",
            link.kind,
            TYPE_NAMES.get(mission_type, mission_type),
            msg.type,
        )

    def mission_current(self, mav, mission_state: int):
        """MISSION_CURRENT with the current item, the total and `mission_state`."""
        n = len(self.lists[M.MAV_MISSION_TYPE_MISSION])
        return mav.mission_current_encode(self.current, n, mission_state, 0)
