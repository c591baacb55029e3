"""Awaitable vehicle operations of a link: commands with ACK futures and retries, HEARTBEAT-confirmed
mode changes and arming, takeoff/land the flavour's way, message intervals, parameters.

`VehicleOperations` is the command half of `VehicleLink` (link.py keeps transport, receive path and
state); it only talks to the vehicle through the link's `_send`, `_register`/`_unregister` waiters and
`wait_for`, so every operation here is driven by messages the link has already accepted.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mavformation.bridge.codec import Codec, Message, param_name
from mavformation.bridge.errors import CommandFailedError
from mavformation.bridge.flavour import Flavour
from mavformation.bridge.link_types import LinkOptions, Waiter
from mavformation.state import FlightMode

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


class VehicleOperations:
    """Mixin of `VehicleLink`: everything that sends a request and waits for the vehicle's answer."""

    if TYPE_CHECKING:  # provided by VehicleLink
        options: LinkOptions
        codec: Codec
        _command_locks: dict[int, asyncio.Lock]

        @property
        def armed(self) -> bool: ...
        @property
        def mode(self) -> FlightMode: ...
        def _require_vehicle(self) -> tuple[int, Flavour]: ...
        def _send(self, frame: bytes) -> bool: ...
        def _register(self, predicate: Callable[[Message], bool]) -> Waiter: ...
        def _unregister(self, waiter: Waiter) -> None: ...
        async def wait_for(self, predicate: Callable[[], bool], timeout_s: float, *,
                           poll_s: float = 0.1) -> bool: ...

    # ------------------------------------------------------------------ commands
    async def command_long(
        self, command: int, params: Sequence[float], *, attempts: int | None = None
    ) -> Message:
        """Send COMMAND_LONG until a COMMAND_ACK arrives; the ACK if ACCEPTED, else CommandFailedError.

        Resent every `command_timeout_s` (confirmation counting up) up to `command_attempts` times; an
        IN_PROGRESS ACK stops the resends and waits up to `in_progress_timeout_s` for the final one.
        """
        sysid, _ = self._require_vehicle()
        return await self._command(
            command, lambda n: self.codec.command_long(sysid, command, params, confirmation=n), attempts
        )

    async def command_int(self, command: int, params: Sequence[float], *, frame: int = 6) -> Message:
        """COMMAND_INT (default frame GLOBAL_RELATIVE_ALT_INT); params 5/6 are lat/lon in 1e7 degrees."""
        sysid, _ = self._require_vehicle()
        return await self._command(
            command, lambda _n: self.codec.command_int(sysid, command, params, frame=frame), None
        )

    async def _command(self, command: int, build: Callable[[int], bytes], attempts: int | None) -> Message:
        sysid, _ = self._require_vehicle()
        opts = self.options
        tries = attempts or opts.command_attempts
        in_progress = False

        def is_final_ack(msg: Message) -> bool:
            nonlocal in_progress
            if msg.get_type() != "COMMAND_ACK" or msg.command != command:
                return False
            if getattr(msg, "target_system", 0) not in (0, opts.gcs_sysid):
                return False  # another ground station's ACK
            if msg.result == MAV_RESULT_IN_PROGRESS:
                in_progress = True
                return False
            return True

        lock = self._command_locks.setdefault(command, asyncio.Lock())
        async with lock:  # one outstanding command per id, so ACKs are unambiguous
            waiter = self._register(is_final_ack)
            try:
                for attempt in range(tries):
                    self._send(build(attempt))
                    done, _ = await asyncio.wait({waiter.future}, timeout=opts.command_timeout_s)
                    if done or in_progress:
                        break
                if in_progress and not waiter.future.done():
                    await asyncio.wait({waiter.future}, timeout=opts.in_progress_timeout_s)
                if not waiter.future.done():
                    waited = tries * opts.command_timeout_s
                    detail = (
                        "stuck IN_PROGRESS" if in_progress
                        else f"no COMMAND_ACK after {tries} sends in {waited:.1f} s"
                    )
                    raise CommandFailedError(command, sysid, None, detail)
                ack = waiter.future.result()
            finally:
                self._unregister(waiter)
        if ack.result != MAV_RESULT_ACCEPTED:
            raise CommandFailedError(command, sysid, int(ack.result))
        return ack

    async def _confirm(self, what: str, command: int, predicate: Callable[[], bool]) -> None:
        sysid, _ = self._require_vehicle()
        if not await self.wait_for(predicate, self.options.confirm_timeout_s):
            raise CommandFailedError(
                command, sysid, MAV_RESULT_ACCEPTED,
                f"acknowledged, but HEARTBEAT shows {self.mode.name} "
                f"{'armed' if self.armed else 'disarmed'} "
                f"instead of {what} after {self.options.confirm_timeout_s} s",
            )

    async def set_mode(self, mode: FlightMode) -> None:
        """DO_SET_MODE with the flavour's numbers, confirmed by a HEARTBEAT reporting `mode`."""
        _, flavour = self._require_vehicle()
        if self.mode is mode:
            return
        await self.command_long(MAV_CMD_DO_SET_MODE, [*flavour.set_mode_params(mode, self.armed), 0, 0, 0, 0])
        await self._confirm(mode.name, MAV_CMD_DO_SET_MODE, lambda: self.mode is mode)

    async def arm(self, *, force: bool = False) -> None:
        if self.armed:
            return
        magic = _FORCE_MAGIC if force else 0.0
        await self.command_long(MAV_CMD_COMPONENT_ARM_DISARM, [1, magic, 0, 0, 0, 0, 0])
        await self._confirm("armed", MAV_CMD_COMPONENT_ARM_DISARM, lambda: self.armed)

    async def disarm(self, *, force: bool = False) -> None:
        if not self.armed:
            return
        magic = _FORCE_MAGIC if force else 0.0
        await self.command_long(MAV_CMD_COMPONENT_ARM_DISARM, [0, magic, 0, 0, 0, 0, 0])
        await self._confirm("disarmed", MAV_CMD_COMPONENT_ARM_DISARM, lambda: not self.armed)

    async def takeoff(self, altitude_m: float) -> None:
        """Arm and take off to `altitude_m` above home the flavour's way (does not wait for the climb)."""
        _, flavour = self._require_vehicle()
        plan = flavour.takeoff_plan(altitude_m)
        for spec in plan.params:
            await self.set_param(spec.name, spec.value, spec.param_type)
        if plan.mode_before_arm is not None:
            await self.set_mode(plan.mode_before_arm)
        await self.arm()
        await self.command_long(MAV_CMD_NAV_TAKEOFF, plan.command_params)

    async def land(self) -> None:
        """MAV_CMD_NAV_LAND here (NaN = current position), confirmed by HEARTBEAT LAND (or disarmed)."""
        nan = math.nan
        await self.command_long(MAV_CMD_NAV_LAND, [0, 0, 0, nan, nan, nan, nan])
        await self._confirm("LAND", MAV_CMD_NAV_LAND, lambda: self.mode is FlightMode.LAND or not self.armed)

    async def hold(self) -> None:
        await self.set_mode(FlightMode.HOLD)

    async def set_message_interval(self, message_id: int, rate_hz: float) -> None:
        """SET_MESSAGE_INTERVAL for this link (rate <= 0 disables the stream)."""
        interval_us = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
        await self.command_long(MAV_CMD_SET_MESSAGE_INTERVAL, [message_id, interval_us, 0, 0, 0, 0, 0])

    async def request_message(self, message_id: int) -> None:
        await self.command_long(MAV_CMD_REQUEST_MESSAGE, [message_id, 0, 0, 0, 0, 0, 0])

    # ------------------------------------------------------------------ params
    async def _param_exchange(self, name: str, build: Callable[[], bytes], accept: Callable[[Message], bool],
                              what: str) -> Message:
        sysid, flavour = self._require_vehicle()
        seen: list[Message] = []  # PARAM_VALUEs of this name that did not match (e.g. a clamped value)

        def matches(m: Message) -> bool:
            if m.get_type() != "PARAM_VALUE" or param_name(m) != name:
                return False
            if accept(m):
                return True
            seen.append(m)
            return False

        waiter = self._register(matches)
        try:
            for _attempt in range(self.options.command_attempts):
                self._send(build())
                done, _ = await asyncio.wait({waiter.future}, timeout=self.options.command_timeout_s)
                if done:
                    return waiter.future.result()
        finally:
            self._unregister(waiter)
        tries = self.options.command_attempts
        if seen:
            kept = flavour.decode_param(seen[-1].param_value, seen[-1].param_type)
            raise CommandFailedError(None, sysid, None, f"{what} {name}: the vehicle reports {kept:g} after "
                                     f"{tries} tries")
        raise CommandFailedError(None, sysid, None, f"{what} {name}: no PARAM_VALUE after {tries} tries")

    async def get_param(self, name: str) -> ParamValue:
        sysid, flavour = self._require_vehicle()
        msg = await self._param_exchange(name, lambda: self.codec.param_request_read(sysid, name),
                                         lambda _m: True, "PARAM_REQUEST_READ")
        return ParamValue(name, flavour.decode_param(msg.param_value, msg.param_type), int(msg.param_type))

    async def set_param(self, name: str, value: float, param_type: int | None = None) -> ParamValue:
        """PARAM_SET, confirmed by the echoed PARAM_VALUE; the type is read first if not given."""
        sysid, flavour = self._require_vehicle()
        kind = param_type if param_type is not None else (await self.get_param(name)).param_type
        wire = flavour.encode_param(value, kind)
        want = np.float32(wire).tobytes()
        msg = await self._param_exchange(
            name, lambda: self.codec.param_set(sysid, name, wire, kind),
            lambda m: np.float32(m.param_value).tobytes() == want, "PARAM_SET",
        )
        return ParamValue(name, flavour.decode_param(msg.param_value, msg.param_type), int(msg.param_type))
