"""The mission protocol, server side: upload, download, clear and set-current for mission/fence/rally.

Items are kept as received (MISSION_ITEM_INT fields). The protocol is driven by the client's retries:
an out-of-order or repeated item makes us re-request the one we need, a repeated MISSION_COUNT restarts
the transfer, and a repeated last item after completion is answered with the same MISSION_ACK (MAVSDK
resends on its 0.5 s timeout when our answer is lost). Legacy MISSION_ITEM / MISSION_REQUEST are
accepted and answered in kind. Frames accepted: the global ones (0, 3, 5, 6 — MAVSDK's Mission plugin
sends frame 3 inside MISSION_ITEM_INT) and MAV_FRAME_MISSION (2) for DO_ commands.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .wire import mavlink

MISSION, FENCE, RALLY = (
    mavlink.MAV_MISSION_TYPE_MISSION,
    mavlink.MAV_MISSION_TYPE_FENCE,
    mavlink.MAV_MISSION_TYPE_RALLY,
)
ALL_TYPES = mavlink.MAV_MISSION_TYPE_ALL
GLOBAL_FRAMES = frozenset(
    getattr(mavlink, f"MAV_FRAME_{name}")
    for name in ("GLOBAL", "GLOBAL_RELATIVE_ALT", "GLOBAL_INT", "GLOBAL_RELATIVE_ALT_INT")
)
RELATIVE_FRAMES = frozenset(
    {mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
)
ACCEPTED_FRAMES = GLOBAL_FRAMES | {mavlink.MAV_FRAME_MISSION}
# the messages MissionServer.handle() answers
PROTOCOL_MESSAGES = frozenset(
    {
        "MISSION_COUNT",
        "MISSION_ITEM_INT",
        "MISSION_ITEM",
        "MISSION_REQUEST_LIST",
        "MISSION_REQUEST_INT",
        "MISSION_REQUEST",
        "MISSION_CLEAR_ALL",
        "MISSION_ACK",
    }
)
NAV_COMMANDS = frozenset(
    getattr(mavlink, f"MAV_CMD_NAV_{name}")
    for name in ("WAYPOINT", "TAKEOFF", "LAND", "RETURN_TO_LAUNCH", "LOITER_TIME", "LOITER_UNLIM", "DELAY")
)


@dataclass(frozen=True, slots=True)
class Item:
    """One stored mission item (MISSION_ITEM_INT semantics: x/y are degrees × 1e7 in global frames)."""

    seq: int
    frame: int
    command: int
    autocontinue: int
    params: tuple[float, float, float, float]
    x: int
    y: int
    z: float
    mission_type: int

    @property
    def is_nav(self) -> bool:
        return self.command in NAV_COMMANDS


@dataclass(slots=True)
class _Upload:
    peer: tuple[int, int]
    link: int
    mission_type: int
    count: int
    items: list[Item] = field(default_factory=list)


Out = tuple[Any, int]  # (pymavlink message, link id to answer on)


def item_from_message(msg: Any, mission_type: int) -> Item:
    """An Item from MISSION_ITEM_INT (or legacy MISSION_ITEM with float degrees)."""
    if msg.get_type() == "MISSION_ITEM":
        x, y = round(msg.x * 1e7), round(msg.y * 1e7)
    else:
        x, y = int(msg.x), int(msg.y)
    return Item(
        int(msg.seq),
        int(msg.frame),
        int(msg.command),
        int(msg.autocontinue),
        (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)),
        x,
        y,
        float(msg.z),
        mission_type,
    )


def check_item(item: Item) -> int:
    """MAV_MISSION_RESULT for one item (ACCEPTED when we can store and fly it)."""
    if item.mission_type == MISSION and item.frame not in ACCEPTED_FRAMES:
        return int(mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
    if (
        item.frame in GLOBAL_FRAMES
        and item.command in (mavlink.MAV_CMD_NAV_WAYPOINT,)
        and not (-90e7 <= item.x <= 90e7 and -180e7 <= item.y <= 180e7)
    ):
        return int(mavlink.MAV_MISSION_INVALID_PARAM5_X)
    return int(mavlink.MAV_MISSION_ACCEPTED)


class MissionServer:
    """Stored plans per mission type and the transfer state machines of one vehicle."""

    def __init__(self, sysid: int) -> None:
        self.sysid = sysid
        self.plans: dict[int, list[Item]] = {MISSION: [], FENCE: [], RALLY: []}
        self.current_seq = 0
        self.version = 0  # bumped on every change of the mission plan
        self._upload: _Upload | None = None
        self._last_done: tuple[tuple[int, int], int, int] | None = None  # (peer, type, count)

    def _ack(self, peer: tuple[int, int], link: int, result: int, mission_type: int) -> Out:
        return mavlink.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type), link

    def _request(self, peer: tuple[int, int], link: int, seq: int, mission_type: int) -> Out:
        return mavlink.MAVLink_mission_request_int_message(peer[0], peer[1], seq, mission_type), link

    def handle(self, msg: Any, peer: tuple[int, int], link: int, home_item: Item | None) -> list[Out]:
        """Answer one mission-protocol message; ``home_item`` is prepended on download (ArduPilot)."""
        kind = msg.get_type()
        mission_type = int(getattr(msg, "mission_type", MISSION))
        if kind == "MISSION_COUNT":
            if mission_type not in self.plans:
                return [self._ack(peer, link, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)]
            if msg.count == 0:
                self._upload = None  # a clear also ends a transfer in progress (its items would revive it)
                self._commit(mission_type, [])
                return [self._ack(peer, link, mavlink.MAV_MISSION_ACCEPTED, mission_type)]
            self._upload = _Upload(peer, link, mission_type, int(msg.count))
            return [self._request(peer, link, 0, mission_type)]
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._on_item(msg, peer, link, mission_type)
        if kind == "MISSION_REQUEST_LIST":
            if mission_type not in self.plans:
                return [self._ack(peer, link, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)]
            count = len(self._download_items(mission_type, home_item))
            return [(mavlink.MAVLink_mission_count_message(peer[0], peer[1], count, mission_type), link)]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            items = self._download_items(mission_type, home_item) if mission_type in self.plans else []
            if not 0 <= msg.seq < len(items):
                return [self._ack(peer, link, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)]
            return [(self._item_message(items[msg.seq], peer, kind == "MISSION_REQUEST"), link)]
        if kind == "MISSION_CLEAR_ALL":
            types = list(self.plans) if mission_type == ALL_TYPES else [mission_type]
            if any(t not in self.plans for t in types):
                return [self._ack(peer, link, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)]
            for t in types:
                self._commit(t, [])
            return [self._ack(peer, link, mavlink.MAV_MISSION_ACCEPTED, mission_type)]
        return []  # MISSION_ACK from the client ends a download; nothing to answer

    def _on_item(self, msg: Any, peer: tuple[int, int], link: int, mission_type: int) -> list[Out]:
        up = self._upload
        if up is None or up.peer != peer or up.mission_type != mission_type:
            if self._last_done == (peer, mission_type, int(msg.seq) + 1):
                return [self._ack(peer, link, mavlink.MAV_MISSION_ACCEPTED, mission_type)]
            return [self._ack(peer, link, mavlink.MAV_MISSION_OPERATION_CANCELLED, mission_type)]
        expected = len(up.items)
        if msg.seq != expected:
            return [self._request(peer, link, expected, mission_type)]
        item = item_from_message(msg, mission_type)
        result = check_item(item)
        if result != mavlink.MAV_MISSION_ACCEPTED:
            self._upload = None
            return [self._ack(peer, link, result, mission_type)]
        up.items.append(item)
        if len(up.items) < up.count:
            return [self._request(peer, link, len(up.items), mission_type)]
        self._upload = None
        self._commit(mission_type, up.items)
        self._last_done = (peer, mission_type, up.count)
        return [self._ack(peer, link, mavlink.MAV_MISSION_ACCEPTED, mission_type)]

    def _commit(self, mission_type: int, items: list[Item]) -> None:
        self.plans[mission_type] = items
        if mission_type == MISSION:
            self.current_seq = 0
            self.version += 1

    def _download_items(self, mission_type: int, home_item: Item | None) -> list[Item]:
        items = self.plans[mission_type]
        if mission_type == MISSION and home_item is not None and not items:
            return [home_item]
        if mission_type == MISSION and home_item is not None:
            return [home_item, *items[1:]]
        return items

    def _item_message(self, item: Item, peer: tuple[int, int], legacy: bool) -> Any:
        current = int(item.seq == self.current_seq and item.mission_type == MISSION)
        # legacy MISSION_ITEM carries degrees as floats, MISSION_ITEM_INT degrees x 1e7 as integers
        make = mavlink.MAVLink_mission_item_message if legacy else mavlink.MAVLink_mission_item_int_message
        x, y = (item.x / 1e7, item.y / 1e7) if legacy else (item.x, item.y)
        return make(
            peer[0],
            peer[1],
            item.seq,
            item.frame,
            item.command,
            current,
            item.autocontinue,
            *item.params,
            x,
            y,
            item.z,
            item.mission_type,
        )

    @property
    def mission(self) -> list[Item]:
        return self.plans[MISSION]
