"""The MAVLink mission protocol, client side: upload, download, clear and set-current of a vehicle's
waypoint plans (MAV_MISSION_TYPE MISSION, FENCE and RALLY), and its progress.

Upload: MISSION_COUNT -> the vehicle asks MISSION_REQUEST_INT(seq) -> we answer MISSION_ITEM_INT(seq)
-> ... -> MISSION_ACK. Download: MISSION_REQUEST_LIST -> MISSION_COUNT -> we ask MISSION_REQUEST_INT(seq)
for each item -> MISSION_ACK from us. The client drives the retries: when the answer to the last message
sent does not come within the retry timeout (`command_timeout_s` of vehicle time at first, then three
times the transfer's slowest recent round trip), that message is sent again (the vehicle re-requests
the item it needs, answers a repeated last item with its ACK, restarts on a repeated MISSION_COUNT).
A transfer fails only when it made no progress for `command_deadline_s` ground seconds, so a long plan
at 30 % loss each way (every exchange gets through with p ~ 0.5) finishes.

Flavour difference: ArduPilot keeps home as MISSION item 0 (`Flavour.mission_seq0_is_home`). Callers
always see the flown items only: an upload puts a home placeholder in front (ArduPilot overwrites it),
a download drops item 0, and `set_current_item` / `mission_progress` shift the numbering by one.
"""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavformation.bridge.codec import AUTOPILOT_COMPID, Codec, Message
from mavformation.bridge.flavour import Flavour
from mavformation.bridge.link_types import LinkOptions
from mavformation.errors import CommandError
from mavformation.state import FlightMode
from mavformation.waypoints.items import FRAME_GLOBAL, NAV_WAYPOINT, PlanType, WaypointItem

if TYPE_CHECKING:
    from mavformation.bridge.clock import VehicleClock
    from mavformation.bridge.telemetry import VehicleTelemetry

MAV_CMD_DO_SET_MISSION_CURRENT = 224
MAV_CMD_DO_PAUSE_CONTINUE = 193
# adaptive retry timeout (`_retry_s`): the slowest of the last RTT_SAMPLES round trips, times RTT_FACTOR
RTT_SAMPLES = 8
RTT_FACTOR = 3.0
MIN_RETRY_WALL_S = 0.05
_ACCEPTED = int(mavlink.MAV_MISSION_ACCEPTED)


class WaypointTransferError(CommandError):
    """A mission-protocol transfer was refused or stalled; the message names vehicle, plan and step."""


@dataclass(frozen=True, slots=True)
class MissionProgress:
    """Where a vehicle is in its flown mission, in caller numbering (0 = first flown item; -1 = none)."""

    current: int
    reached: int


def result_name(result: int) -> str:
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT {result}"


class WaypointOperations:
    """Mixin of `VehicleLink`: the mission protocol over the link's codec, send path and waiters."""

    if TYPE_CHECKING:  # provided by VehicleLink / VehicleOperations
        options: LinkOptions
        codec: Codec
        telemetry: VehicleTelemetry
        vehicle_clock: VehicleClock

        def _require_vehicle(self) -> tuple[int, Flavour]: ...
        def _send(self, frame: bytes) -> bool: ...
        def _ground_s(self, vehicle_s: float) -> float: ...
        async def _next_message(self, predicate: Callable[[Message], bool],
                                timeout_s: float) -> Message | None: ...
        async def command_long(self, command: int, params: Sequence[float], *,
                               deadline_s: float | None = None) -> Message: ...
        async def set_mode(self, mode: FlightMode, *, deadline_s: float | None = None) -> None: ...

    # ------------------------------------------------------------------ helpers
    def _home_offset(self, kind: PlanType) -> int:
        _, flavour = self._require_vehicle()
        return 1 if kind is PlanType.MISSION and flavour.mission_seq0_is_home else 0

    def _encode_item(self, item: WaypointItem, seq: int, kind: PlanType) -> bytes:
        sysid, _ = self._require_vehicle()
        return self.codec.encode(self.codec.mav.mission_item_int_encode(
            sysid, AUTOPILOT_COMPID, seq, item.frame, item.command, 0, int(item.autocontinue),
            *item.params, round(item.lat_deg * 1e7), round(item.lon_deg * 1e7), item.alt_m, int(kind)))

    def _fail(self, kind: PlanType, what: str) -> WaypointTransferError:
        sysid, _ = self._require_vehicle()
        return WaypointTransferError(f"sysid {sysid}: {kind.name} plan {what}")

    def _retry_s(self, round_trips: deque[float]) -> float:
        """How long to wait for an answer before sending again (ground seconds): `command_timeout_s`
        (vehicle time) until the transfer has seen answers, then `RTT_FACTOR` times the slowest recent
        round trip, at least `MIN_RETRY_WALL_S`. On a fast link a lost exchange then costs milliseconds
        instead of half a second; a slow one (a radio) keeps a timeout its answers fit in."""
        fixed = self._ground_s(self.options.command_timeout_s)
        if len(round_trips) < RTT_SAMPLES // 2:
            return fixed
        return min(fixed, max(MIN_RETRY_WALL_S, RTT_FACTOR * max(round_trips)))

    async def _converse(self, kind: PlanType, first: bytes,
                        answer: Callable[[Message], tuple[bytes | None, bool] | None], what: str) -> None:
        """Send `first`, then feed every protocol reply to `answer`, which returns (next frame to send
        or None to stop, progress made) or None to ignore the reply. Unanswered sends are repeated;
        WaypointTransferError after `command_deadline_s` ground seconds without progress."""
        loop = asyncio.get_running_loop()
        opts = self.options
        last_progress = loop.time()
        frame: bytes | None = first
        round_trips: deque[float] = deque(maxlen=RTT_SAMPLES)

        def ours(msg: Message) -> bool:
            return (msg.get_type() in _REPLIES and int(getattr(msg, "mission_type", 0)) == kind
                    and getattr(msg, "target_system", 0) in (0, opts.gcs_sysid))

        sends = 0
        while frame is not None:
            if loop.time() - last_progress > opts.command_deadline_s:
                raise self._fail(kind, f"{what}: no progress for {opts.command_deadline_s:g} s "
                                       f"({sends} sends)")
            self._send(frame)
            sends += 1
            sent_at = loop.time()
            until = sent_at + self._retry_s(round_trips)
            while (left := until - loop.time()) > 0:
                msg = await self._next_message(ours, left)
                if msg is None:
                    break
                round_trips.append(loop.time() - sent_at)
                step = answer(msg)
                if step is None:
                    continue
                frame, progressed = step
                if progressed:
                    last_progress = loop.time()
                break

    # ------------------------------------------------------------------ transfers
    async def upload_plan(self, kind: PlanType, items: Sequence[WaypointItem],
                          home: tuple[float, float, float] | None = None) -> None:
        """Replace the vehicle's `kind` plan by `items` (home: the ArduPilot item-0 placeholder's place)."""
        sysid, _ = self._require_vehicle()
        wire = list(items)
        if self._home_offset(kind):
            lat, lon, alt = home if home is not None else (
                (wire[0].lat_deg, wire[0].lon_deg, 0.0) if wire else (0.0, 0.0, 0.0))
            wire.insert(0, WaypointItem(NAV_WAYPOINT, FRAME_GLOBAL, (0.0, 0.0, 0.0, 0.0), lat, lon, alt))
        count = len(wire)
        frames = [self._encode_item(item, seq, kind) for seq, item in enumerate(wire)]
        count_frame = self.codec.encode(self.codec.mav.mission_count_encode(sysid, AUTOPILOT_COMPID, count,
                                                                            int(kind)))
        best = -1

        def answer(msg: Message) -> tuple[bytes | None, bool] | None:
            nonlocal best
            if msg.get_type() == "MISSION_ACK":
                if msg.type != _ACCEPTED:
                    raise self._fail(kind, f"upload refused: {result_name(int(msg.type))}")
                # an ACCEPTED before we sent the last item is a late answer to something older
                return (None, True) if best >= count - 1 else None
            if msg.get_type() not in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                return None
            seq = int(msg.seq)
            if not 0 <= seq < count:
                return None
            progressed = seq > best
            best = max(best, seq)
            return frames[seq], progressed

        await self._converse(kind, count_frame, answer, f"upload of {count} items")

    async def download_plan(self, kind: PlanType) -> tuple[WaypointItem, ...]:
        """The vehicle's `kind` plan as stored (without ArduPilot's home item)."""
        sysid, _ = self._require_vehicle()
        mav = self.codec.mav
        items: list[WaypointItem] = []
        count = -1

        def request(seq: int) -> bytes:
            return self.codec.encode(mav.mission_request_int_encode(sysid, AUTOPILOT_COMPID, seq, int(kind)))

        def answer(msg: Message) -> tuple[bytes | None, bool] | None:
            nonlocal count
            kind_name = msg.get_type()
            if kind_name == "MISSION_ACK":
                raise self._fail(kind, f"download refused: {result_name(int(msg.type))}")
            if kind_name == "MISSION_COUNT":
                if count >= 0:
                    return None
                count = int(msg.count)
                return (request(0), True) if count else (None, True)
            if kind_name != "MISSION_ITEM_INT" or int(msg.seq) != len(items):
                return None
            items.append(WaypointItem(int(msg.command), int(msg.frame),
                                      (float(msg.param1), float(msg.param2), float(msg.param3),
                                       float(msg.param4)),
                                      msg.x / 1e7, msg.y / 1e7, float(msg.z), bool(msg.autocontinue)))
            return (request(len(items)) if len(items) < count else None), True

        # a timeout repeats the last request: the list request until the count came, then the item's
        first = self.codec.encode(mav.mission_request_list_encode(sysid, AUTOPILOT_COMPID, int(kind)))
        await self._converse(kind, first, answer, "download")
        # the vehicle needs our ACK to close the transfer; a lost one only leaves it waiting briefly
        self._send(self.codec.encode(mav.mission_ack_encode(sysid, AUTOPILOT_COMPID, _ACCEPTED, int(kind))))
        return tuple(items[self._home_offset(kind):])

    async def clear_plan(self, kind: PlanType) -> None:
        """MISSION_CLEAR_ALL of one plan type until the vehicle ACKs it."""
        sysid, _ = self._require_vehicle()
        frame = self.codec.encode(self.codec.mav.mission_clear_all_encode(sysid, AUTOPILOT_COMPID, int(kind)))

        def answer(msg: Message) -> tuple[bytes | None, bool] | None:
            if msg.get_type() != "MISSION_ACK":
                return None
            if msg.type != _ACCEPTED:
                raise self._fail(kind, f"clear refused: {result_name(int(msg.type))}")
            return None, True

        await self._converse(kind, frame, answer, "clear")

    async def set_current_item(self, index: int) -> None:
        """Make flown item `index` (0 = first) the current one (MAV_CMD_DO_SET_MISSION_CURRENT)."""
        seq = index + self._home_offset(PlanType.MISSION)
        await self.command_long(MAV_CMD_DO_SET_MISSION_CURRENT, [seq, 0, 0, 0, 0, 0, 0])

    async def pause_mission(self, pause: bool) -> None:
        """Pause the mission being flown (the vehicle brakes to a stop and holds) or continue it toward its
        current item, the flavour's way: DO_PAUSE_CONTINUE (ACK) or a switch to HOLD / back to MISSION
        (confirmed by HEARTBEAT)."""
        _, flavour = self._require_vehicle()
        if flavour.pauses_missions_in_place:
            await self.command_long(MAV_CMD_DO_PAUSE_CONTINUE, [0.0 if pause else 1.0, 0, 0, 0, 0, 0, 0])
        else:
            await self.set_mode(FlightMode.HOLD if pause else FlightMode.MISSION)

    def mission_progress(self) -> MissionProgress:
        """The latest MISSION_CURRENT and MISSION_ITEM_REACHED, in caller numbering."""
        offset = self._home_offset(PlanType.MISSION)
        tel = self.telemetry
        return MissionProgress(tel.mission_current_seq - offset if tel.mission_current_seq >= 0 else -1,
                               tel.mission_reached_seq - offset if tel.mission_reached_seq >= 0 else -1)


_REPLIES = frozenset({"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_COUNT",
                      "MISSION_ITEM_INT"})
