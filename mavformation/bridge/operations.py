"""Awaitable vehicle operations of a link: commands with ACK futures and retries, state-confirmed mode
changes, arming, takeoff and landing, message intervals, parameters.

`VehicleOperations` is the command half of `VehicleLink` (link.py keeps transport, receive path and
state); it only talks to the vehicle through the link's `_send`, `_register`/`_unregister` waiters and
`wait_for`, so every operation here is driven by messages the link has already accepted.

Every operation is built to survive a lossy link (30 % loss and 50 ms each way are tested): it is resent
with backoff — first after `command_timeout_s`, each wait `command_backoff` times longer, at most
`command_max_interval_s`, all in *vehicle* seconds (so a sim at speed-up K is retried K times faster
in ground time and a vehicle-side timer such as PX4's preflight auto-disarm never outruns the
retries) — until its effect is observed or `command_deadline_s` ground seconds have passed. The
observed state is the proof of success: HEARTBEAT mode and armed flag for mode changes, arming and
landing; EXTENDED_SYS_STATE (or the climb) for a take-off; the echoed PARAM_VALUE for a parameter. So an
ACK lost while the state changed is still success, and a retry that reaches the vehicle after the change
(ACCEPTED again, or refused because there is nothing left to do) does not fail it: a refusal fails the
operation only if the state still disagrees `refusal_grace_s` vehicle seconds later. Commands without an
observable effect (message intervals, message requests) are confirmed by their ACK.
"""

from __future__ import annotations

import asyncio
import functools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavformation.bridge.codec import Codec, Message, param_name
from mavformation.bridge.errors import CommandFailedError
from mavformation.bridge.flavour import Flavour
from mavformation.bridge.link_types import LinkOptions, Waiter
from mavformation.state import FlightMode, LandedState

if TYPE_CHECKING:
    from mavformation.bridge.clock import VehicleClock
    from mavformation.bridge.telemetry import VehicleTelemetry

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
_FORCE_MAGIC = 21196.0  # COMPONENT_ARM_DISARM param2 that forces arm/disarm


@dataclass(frozen=True, slots=True)
class ParamValue:
    """A parameter as the vehicle reported it (value decoded with the flavour's encoding)."""

    name: str
    value: float
    param_type: int


_MIN_INTERVAL_WALL_S = 0.01  # never resend faster than this on the ground clock
_TAKEOFF_CLIMB_M = 0.3  # a climb this large since the command proves a take-off


def _timesync_reply(sent_ns: int, msg: Message) -> bool:
    return bool(msg.get_type() == "TIMESYNC" and msg.tc1 != 0 and msg.ts1 == sent_ns)


class VehicleOperations:
    """Mixin of `VehicleLink`: everything that sends a request and waits for the vehicle's answer."""

    if TYPE_CHECKING:  # provided by VehicleLink
        options: LinkOptions
        codec: Codec
        telemetry: VehicleTelemetry
        vehicle_clock: VehicleClock
        _command_locks: dict[int, asyncio.Lock]
        _time_source: Callable[[], float | None] | None

        @property
        def armed(self) -> bool: ...
        @property
        def mode(self) -> FlightMode: ...
        def _require_vehicle(self) -> tuple[int, Flavour]: ...
        def _vehicle_age_s(self, stamp_s: float | None) -> float | None: ...
        def _send(self, frame: bytes) -> bool: ...
        def _register(self, predicate: Callable[[Message], bool]) -> Waiter: ...
        def _unregister(self, waiter: Waiter) -> None: ...
        async def wait_for(self, predicate: Callable[[], bool], timeout_s: float, *,
                           poll_s: float = 0.1) -> bool: ...

    # ------------------------------------------------------------------ timing
    def _ground_s(self, vehicle_s: float) -> float:
        """Ground seconds for `vehicle_s` seconds of the vehicle's clock (never slower than real time)."""
        return max(vehicle_s / max(self.vehicle_clock.rate(), 1.0), _MIN_INTERVAL_WALL_S)

    async def _next_message(self, predicate: Callable[[Message], bool], timeout_s: float) -> Message | None:
        """The next accepted message matching `predicate` within `timeout_s` ground seconds, else None."""
        waiter = self._register(predicate)
        try:
            done, _ = await asyncio.wait({waiter.future}, timeout=timeout_s)
            return waiter.future.result() if done else None
        finally:
            self._unregister(waiter)

    def _describe_state(self) -> str:
        return f"HEARTBEAT shows {self.mode.name} {'armed' if self.armed else 'disarmed'}"

    # ------------------------------------------------------------------ commands
    async def command_long(self, command: int, params: Sequence[float], *,
                           deadline_s: float | None = None) -> Message:
        """Send COMMAND_LONG until a final COMMAND_ACK arrives; the ACK if ACCEPTED, else CommandFailedError.

        Resent with backoff (confirmation counting up) until `deadline_s` (default `command_deadline_s`)
        ground seconds; an IN_PROGRESS ACK holds the resends for `in_progress_timeout_s`.
        """
        sysid, _ = self._require_vehicle()
        ack = await self._exchange(
            command, lambda n: self.codec.command_long(sysid, command, params, confirmation=n),
            confirmed=None, deadline_s=deadline_s)
        assert ack is not None
        return ack

    async def command_int(self, command: int, params: Sequence[float], *, frame: int = 6,
                          deadline_s: float | None = None) -> Message:
        """COMMAND_INT (default frame GLOBAL_RELATIVE_ALT_INT); params 5/6 are lat/lon in 1e7 degrees."""
        sysid, _ = self._require_vehicle()
        ack = await self._exchange(
            command, lambda _n: self.codec.command_int(sysid, command, params, frame=frame),
            confirmed=None, deadline_s=deadline_s)
        assert ack is not None
        return ack

    async def command_confirmed(self, command: int, params: Sequence[float], confirmed: Callable[[], bool],
                                *, what: str, describe: Callable[[], str] | None = None,
                                deadline_s: float | None = None) -> None:
        """COMMAND_LONG until `confirmed()` holds (the observed state; `what` names it for errors).

        Returns at once if it already holds. An ACK is not needed and not enough: ACCEPTED without the
        state is retried until the deadline; a refusal stands only if the state still disagrees after
        `refusal_grace_s`. `describe()` says what the vehicle shows instead (default: mode and arming).
        """
        sysid, _ = self._require_vehicle()
        await self._exchange(
            command, lambda n: self.codec.command_long(sysid, command, params, confirmation=n),
            confirmed=confirmed, what=what, describe=describe or self._describe_state, deadline_s=deadline_s)

    async def _exchange(self, command: int, build: Callable[[int], bytes], *,
                        confirmed: Callable[[], bool] | None, what: str = "",
                        describe: Callable[[], str] | None = None,
                        deadline_s: float | None = None) -> Message | None:
        """The retry engine behind every command (see the module docstring). Returns the final ACK when
        confirmation is by ACK (`confirmed` None), else None."""
        sysid, _ = self._require_vehicle()
        opts = self.options
        loop = asyncio.get_running_loop()
        started = loop.time()
        deadline = started + (opts.command_deadline_s if deadline_s is None else deadline_s)
        if confirmed is not None and confirmed():
            return None

        def wanted(msg: Message) -> bool:
            if msg.get_type() == "COMMAND_ACK" and msg.command == command:
                return getattr(msg, "target_system", 0) in (0, opts.gcs_sysid)  # not another GCS's ACK
            return confirmed is not None and confirmed()

        sends, accepted, interval = 0, False, opts.command_timeout_s
        lock = self._command_locks.setdefault(command, asyncio.Lock())
        async with lock:  # one outstanding command per id, so ACKs are unambiguous
            while loop.time() < deadline:
                self._send(build(sends))
                sends += 1
                until = min(loop.time() + self._ground_s(interval), deadline)
                while (left := until - loop.time()) > 0:
                    msg = await self._next_message(wanted, left)
                    if confirmed is not None and confirmed():
                        return None
                    if msg is None or msg.get_type() != "COMMAND_ACK":
                        continue
                    if msg.result == MAV_RESULT_IN_PROGRESS:
                        until = min(loop.time() + opts.in_progress_timeout_s, deadline)
                    elif msg.result == MAV_RESULT_ACCEPTED:
                        if confirmed is None:
                            return msg
                        accepted = True  # now the state must show it; resend when this wait ends
                    elif confirmed is None or not await self.wait_for(
                            confirmed, self._ground_s(opts.refusal_grace_s)):
                        raise CommandFailedError(command, sysid, int(msg.result))
                    else:
                        return None  # refused, but the state shows it done: an earlier send did it
                interval = min(interval * opts.command_backoff, opts.command_max_interval_s)
        waited = f"after {sends} sends in {loop.time() - started:.1f} s"
        if accepted:
            shows = describe() if describe is not None else "no sign of it"
            raise CommandFailedError(command, sysid, MAV_RESULT_ACCEPTED,
                                     f"acknowledged, but {shows} instead of {what} {waited}")
        raise CommandFailedError(command, sysid, None, waited)

    async def set_mode(self, mode: FlightMode, *, deadline_s: float | None = None) -> None:
        """DO_SET_MODE with the flavour's numbers until a HEARTBEAT reports `mode`."""
        _, flavour = self._require_vehicle()
        await self.command_confirmed(
            MAV_CMD_DO_SET_MODE, [*flavour.set_mode_params(mode, self.armed), 0, 0, 0, 0],
            lambda: self.mode is mode, what=mode.name, deadline_s=deadline_s)

    async def arm(self, *, force: bool = False, deadline_s: float | None = None) -> None:
        magic = _FORCE_MAGIC if force else 0.0
        await self.command_confirmed(MAV_CMD_COMPONENT_ARM_DISARM, [1, magic, 0, 0, 0, 0, 0],
                                     lambda: self.armed, what="armed", deadline_s=deadline_s)

    async def disarm(self, *, force: bool = False, deadline_s: float | None = None) -> None:
        magic = _FORCE_MAGIC if force else 0.0
        await self.command_confirmed(MAV_CMD_COMPONENT_ARM_DISARM, [0, magic, 0, 0, 0, 0, 0],
                                     lambda: not self.armed, what="disarmed", deadline_s=deadline_s)

    async def takeoff(self, altitude_m: float) -> None:
        """Arm and take off to `altitude_m` above home the flavour's way (does not wait for the climb).

        The take-off counts as started once EXTENDED_SYS_STATE says TAKEOFF / IN_AIR, the HEARTBEAT shows
        the take-off mode, or the vehicle climbed `_TAKEOFF_CLIMB_M`.
        """
        _, flavour = self._require_vehicle()
        plan = flavour.takeoff_plan(altitude_m)
        for spec in plan.params:
            await self.set_param(spec.name, spec.value, spec.param_type)
        if plan.mode_before_arm is not None:
            await self.set_mode(plan.mode_before_arm)
        await self.arm()
        start_down = float(self.telemetry.position_ned_m[2])

        def started() -> bool:
            tel = self.telemetry
            climbed = start_down - float(tel.position_ned_m[2])
            return (tel.landed_state in (LandedState.TAKEOFF, LandedState.IN_AIR)
                    or self.mode is FlightMode.TAKEOFF or climbed >= _TAKEOFF_CLIMB_M)

        def shows() -> str:
            return f"{self._describe_state()}, landed state {self.telemetry.landed_state.name}"

        await self.command_confirmed(MAV_CMD_NAV_TAKEOFF, plan.command_params, started,
                                     what="a take-off", describe=shows)

    async def land(self, *, deadline_s: float | None = None) -> None:
        """MAV_CMD_NAV_LAND here (NaN = current position) until HEARTBEAT shows LAND (or disarmed)."""
        nan = math.nan
        await self.command_confirmed(MAV_CMD_NAV_LAND, [0, 0, 0, nan, nan, nan, nan],
                                     lambda: self.mode is FlightMode.LAND or not self.armed, what="LAND",
                                     deadline_s=deadline_s)

    async def hold(self, *, deadline_s: float | None = None) -> None:
        await self.set_mode(FlightMode.HOLD, deadline_s=deadline_s)

    async def set_message_interval(self, message_id: int, rate_hz: float) -> None:
        """SET_MESSAGE_INTERVAL for this link (rate <= 0 disables the stream)."""
        interval_us = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
        await self.command_long(MAV_CMD_SET_MESSAGE_INTERVAL, [message_id, interval_us, 0, 0, 0, 0, 0])

    async def request_message(self, message_id: int) -> None:
        await self.command_long(MAV_CMD_REQUEST_MESSAGE, [message_id, 0, 0, 0, 0, 0, 0])

    async def fetch_message(self, name: str, *, timeout_s: float,
                            accept: Callable[[Message], bool] | None = None) -> Message | None:
        """The next message `name` (e.g. "AUTOPILOT_VERSION") that `accept`s, REQUEST_MESSAGE resent with
        backoff until it is heard — a streamed copy counts too — or `timeout_s` ground seconds passed
        (None).

        No ACK is awaited: on a lossy link the message itself is the answer, and a lost request or a lost
        reply are both cured by the next send.
        """
        sysid, _ = self._require_vehicle()
        message_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
        opts = self.options
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s

        def wanted(msg: Message) -> bool:
            return bool(msg.get_type() == name and (accept is None or accept(msg)))

        sends, interval = 0, opts.command_timeout_s
        while (left := deadline - loop.time()) > 0:
            self._send(self.codec.command_long(sysid, MAV_CMD_REQUEST_MESSAGE, [message_id, 0, 0, 0, 0, 0, 0],
                                               confirmation=min(sends, 255)))
            sends += 1
            msg = await self._next_message(wanted, min(self._ground_s(interval), left))
            if msg is not None:
                return msg
            interval = min(interval * opts.command_backoff, opts.command_max_interval_s)
        return None

    async def timesync_rtt(self, *, tries: int, timeout_s: float) -> float | None:
        """Seconds of one TIMESYNC round trip (the first answered of up to `tries` requests, each waited
        for `timeout_s / tries`), None if none came back. Measured on the vehicles' clock source when
        there is one (`use_clock`: a lockstep sim, which stops while a starved ground is late, so the
        round trip is the vehicle seconds a setpoint would age), else on the ground's clock (a real
        vehicle's clock runs at the same rate)."""
        self._require_vehicle()
        for _ in range(tries):
            stamp_ns = time.monotonic_ns()
            sent_vehicle_s = self._time_source() if self._time_source is not None else None
            self._send(self.codec.encode(mavlink.MAVLink_timesync_message(0, stamp_ns)))
            reply = await self._next_message(functools.partial(_timesync_reply, stamp_ns), timeout_s / tries)
            if reply is not None:
                age = self._vehicle_age_s(sent_vehicle_s)
                return age if age is not None else (time.monotonic_ns() - stamp_ns) / 1e9
        return None

    # ------------------------------------------------------------------ params
    async def _param_exchange(self, name: str, build: Callable[[], bytes], accept: Callable[[Message], bool],
                              what: str, deadline_s: float | None) -> Message:
        """Send `build()` with backoff until a PARAM_VALUE of `name` that `accept`s arrives (the deadline
        as for commands); a PARAM_VALUE that does not match (e.g. a clamped value) is named in the error."""
        sysid, flavour = self._require_vehicle()
        opts = self.options
        loop = asyncio.get_running_loop()
        started = loop.time()
        deadline = started + (opts.command_deadline_s if deadline_s is None else deadline_s)
        seen: list[Message] = []  # PARAM_VALUEs of this name that did not match

        def matches(m: Message) -> bool:
            if m.get_type() != "PARAM_VALUE" or param_name(m) != name:
                return False
            if accept(m):
                return True
            seen.append(m)
            return False

        sends, interval = 0, opts.command_timeout_s
        while loop.time() < deadline:
            self._send(build())
            sends += 1
            wait = min(self._ground_s(interval), deadline - loop.time())
            msg = await self._next_message(matches, wait)
            if msg is not None:
                return msg
            interval = min(interval * opts.command_backoff, opts.command_max_interval_s)
        waited = f"after {sends} sends in {loop.time() - started:.1f} s"
        if seen:
            kept = flavour.decode_param(seen[-1].param_value, seen[-1].param_type)
            raise CommandFailedError(None, sysid, None,
                                     f"{what} {name}: the vehicle reports {kept:g} {waited}")
        raise CommandFailedError(None, sysid, None, f"{what} {name}: no PARAM_VALUE {waited}")

    async def get_param(self, name: str, *, deadline_s: float | None = None) -> ParamValue:
        sysid, flavour = self._require_vehicle()
        msg = await self._param_exchange(name, lambda: self.codec.param_request_read(sysid, name),
                                         lambda _m: True, "PARAM_REQUEST_READ", deadline_s)
        return ParamValue(name, flavour.decode_param(msg.param_value, msg.param_type), int(msg.param_type))

    async def set_param(self, name: str, value: float, param_type: int | None = None, *,
                        deadline_s: float | None = None) -> ParamValue:
        """PARAM_SET until the vehicle echoes the value (PARAM_VALUE); the type is read first if not given."""
        sysid, flavour = self._require_vehicle()
        kind = param_type if param_type is not None else (await self.get_param(name)).param_type
        wire = flavour.encode_param(value, kind)
        want = np.float32(wire).tobytes()
        msg = await self._param_exchange(
            name, lambda: self.codec.param_set(sysid, name, wire, kind),
            lambda m: np.float32(m.param_value).tobytes() == want, "PARAM_SET", deadline_s,
        )
        return ParamValue(name, flavour.decode_param(msg.param_value, msg.param_type), int(msg.param_type))
