"""One vehicle's MAVLink link: transport, discovery, state tracking, heartbeat watchdog, waiting.

A `VehicleLink` owns a transport (`transport.py`), a codec (`codec.py`) and a flavour (`flavour.py`).
It sends a GCS HEARTBEAT at 1 Hz, adopts the first HEARTBEAT from compid 1 as its vehicle, and folds
that vehicle's telemetry into the latest-value fields behind `state()`. Awaitable operations (commands,
mode changes, params: `operations.py`) wait on message predicates registered in `_waiters`; the
synchronous `send_setpoint` never awaits, so it is safe inside a control step.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from mavformation.bridge.clock import VehicleClock
from mavformation.bridge.codec import AUTOPILOT_COMPID, Codec, Message
from mavformation.bridge.endpoints import Endpoint
from mavformation.bridge.flavour import Flavour
from mavformation.bridge.flavour_registry import select_flavour
from mavformation.bridge.guard import HeartbeatConfirmation, LinkGuard, signing_hint
from mavformation.bridge.link_types import LinkOptions, Waiter
from mavformation.bridge.operations import VehicleOperations
from mavformation.bridge.shared import SharedUdpEndpoint, UdpView
from mavformation.bridge.telemetry import VehicleTelemetry
from mavformation.bridge.transport import Address, SerialTransport, TcpTransport, UdpTransport, open_transport
from mavformation.bridge.waypoint_protocol import WaypointOperations
from mavformation.errors import LinkError
from mavformation.state import FlightMode, Setpoint, VehicleState, vec3

logger = logging.getLogger(__name__)

Direction = Literal["in", "out"]
Tap = Callable[[int, Direction, bytes], None]
"""Raw-frame observer: (wall-clock µs since the epoch, "in" | "out", one MAVLink frame)."""

MAV_TYPE_GCS = 6


@dataclass(slots=True)
class _Heartbeat:
    ground_s: float = -math.inf
    vehicle_s: float | None = None  # the clock source's time at arrival (with `use_clock`)
    autopilot: int | None = None
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    mode: FlightMode = FlightMode.UNKNOWN

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & 128)


class VehicleLink(VehicleOperations, WaypointOperations):
    """MAVLink link to one vehicle (compid 1) over one endpoint; commands and params in `operations.py`,
    the mission protocol in `waypoint_protocol.py`."""

    def __init__(
        self,
        endpoint: Endpoint | str,
        *,
        flavour: str | Flavour = "auto",
        options: LinkOptions | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock_us: Callable[[], int] = lambda: time.time_ns() // 1000,
        expected_sysid: int | None = None,
        shared: SharedUdpEndpoint | None = None,
    ) -> None:
        """`expected_sysid` makes discovery accept only that vehicle; `shared` (which needs it) puts the
        link on a UDP endpoint that other vehicles' links use too."""
        self.endpoint = endpoint if isinstance(endpoint, Endpoint) else Endpoint.parse(endpoint)
        if shared is not None and expected_sysid is None:
            raise ValueError(f"{self.endpoint.url}: a shared endpoint needs the link's expected_sysid")
        self._expected_sysid = expected_sysid
        self._shared = shared
        self.options = options or LinkOptions()
        self._requested_flavour = flavour
        self._clock = clock
        self._wall_clock_us = wall_clock_us
        self.codec = Codec(self.options.gcs_sysid, self.options.gcs_compid, signing=self.options.signing)
        self.flavour: Flavour | None = None if flavour == "auto" else select_flavour(flavour, None)
        self.sysid: int | None = None
        self.telemetry = VehicleTelemetry()
        self.vehicle_clock = VehicleClock()
        self.statustexts: deque[tuple[int, str]] = deque(maxlen=self.options.statustext_keep)
        self._heartbeat = _Heartbeat()
        self._taps: list[Tap] = []
        self._waiters: list[Waiter] = []
        self._command_locks: dict[int, asyncio.Lock] = {}
        self._transport: UdpTransport | TcpTransport | SerialTransport | UdpView | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._opened_s = clock()
        self._was_ok = False
        self._other_sysids: set[int] = set()
        self.guard = LinkGuard()
        self._confirmation = HeartbeatConfirmation()
        self._time_source: Callable[[], float | None] | None = None

    # ------------------------------------------------------------------ lifecycle
    async def open(self) -> None:
        """Open the transport and start the GCS heartbeat (1 Hz) / watchdog task."""
        if self._transport is not None:
            raise LinkError(f"{self.endpoint.url}: link already open")
        if self._shared is not None and self._expected_sysid is not None:
            self._transport = await self._shared.attach(self._expected_sysid, self._on_bytes)
        else:
            self._transport = await open_transport(self.endpoint, self._on_bytes)
        self._opened_s = self._clock()
        self._tasks.append(asyncio.create_task(self._heartbeat_loop(), name=f"gcs-heartbeat {self.name}"))

    async def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._tasks.clear()
        for waiter in self._waiters:
            if not waiter.future.done():
                waiter.future.set_exception(LinkError(f"{self.name}: link closed"))
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    @property
    def name(self) -> str:
        who = f"sysid {self.sysid}" if self.sysid is not None else "undiscovered vehicle"
        return f"{who} @ {self.endpoint.url}"

    @property
    def local_address(self) -> Address | None:
        """The bound (host, port) of a UDP link (useful with port 0 in tests)."""
        return self._transport.local if isinstance(self._transport, UdpTransport | UdpView) else None

    def add_tap(self, tap: Tap) -> None:
        """Observe every raw frame in both directions (e.g. a tlog writer)."""
        self._taps.append(tap)

    # ------------------------------------------------------------------ receive path
    def _on_bytes(self, data: bytes, source: Address | None, datagram: bool) -> None:
        # the hot path at a sim speed-up (~1000 datagrams per ground second and vehicle): one clock
        # read and one tap stamp per datagram, the remote bound once. The taps (tlog, recording) see
        # what passed the codec's signing gate and the address binding, never a spoofer's frames.
        messages = self.codec.parse_datagram(data) if datagram else self.codec.parse(data)
        if not messages or not self.guard.from_bound(source, messages, self.sysid):
            return  # our sysid from another address: dropped and counted, the link stays where it is
        now = self._clock()
        if self._taps:
            stamp = self._wall_clock_us()
            for msg in messages:
                self._tap("in", bytes(msg.get_msgbuf()), stamp)
        for msg in messages:
            if self._accept(msg):
                if self.guard.bind(source) and self._transport is not None:
                    assert source is not None
                    self._transport.adopt_remote(source)
                self._dispatch(msg, now)

    def _accept(self, msg: Message) -> bool:
        """True if `msg` comes from our vehicle's autopilot; discovers the vehicle on its first HEARTBEAT."""
        src_system, src_component = msg.get_srcSystem(), msg.get_srcComponent()
        if src_component != AUTOPILOT_COMPID:
            return False
        if self.sysid is None:
            if msg.get_type() != "HEARTBEAT" or msg.type == MAV_TYPE_GCS or src_system == 0:
                return False
            if self._expected_sysid is not None and src_system != self._expected_sysid:
                return False
            self.sysid = src_system
            if self.flavour is None:
                self.flavour = select_flavour(self._requested_flavour, msg.autopilot)
            logger.info("%s: discovered (autopilot %d, flavour %s)", self.name, msg.autopilot,
                        self.flavour.name)
        if src_system != self.sysid:
            if src_system not in self._other_sysids:
                self._other_sysids.add(src_system)
                logger.warning("%s: ignoring traffic from another system %d", self.name, src_system)
            return False
        return True

    def _dispatch(self, msg: Message, now: float) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.type == MAV_TYPE_GCS:
                return
            assert self.flavour is not None  # set on discovery
            hb = self._heartbeat
            hb.ground_s, hb.autopilot, hb.system_status = now, msg.autopilot, msg.system_status
            hb.vehicle_s = self._time_source() if self._time_source is not None else None
            hb.base_mode, hb.custom_mode = msg.base_mode, msg.custom_mode
            hb.mode = self.flavour.decode_mode(msg.base_mode, msg.custom_mode)
            self._confirmation.observe(msg.base_mode, msg.custom_mode)
        elif kind == "STATUSTEXT":
            self.statustexts.append((int(msg.severity), str(msg.text).rstrip("\x00")))
            logger.info("%s: STATUSTEXT %s", self.name, str(msg.text).rstrip("\x00"))
        else:
            tel = self.telemetry
            if kind == "LOCAL_POSITION_NED" and not self.guard.plausible(msg, tel.local_time_ms,
                                                                          tel.position_ned_m):
                return  # not believed: the previous sample stays (and ages)
            stamp_ms = tel.update(msg, now)
            if stamp_ms is not None:
                self.vehicle_clock.observe(stamp_ms / 1000.0, now)
        if not self._waiters:
            return
        for waiter in list(self._waiters):
            if waiter.future.done():
                continue
            try:
                matched = waiter.predicate(msg)
            except Exception as exc:  # a broken predicate fails its own waiter, not the receive path
                waiter.future.set_exception(exc)
                continue
            if matched:
                waiter.future.set_result(msg)

    def _tap(self, direction: Direction, frame: bytes, stamp: int | None = None) -> None:
        if stamp is None:
            stamp = self._wall_clock_us()
        for tap in tuple(self._taps):
            try:
                tap(stamp, direction, frame)
            except Exception:  # a broken sink must not take the link down; drop it once, loudly
                logger.exception("%s: frame tap %r failed and was removed", self.name, tap)
                self._taps.remove(tap)

    # ------------------------------------------------------------------ state
    @property
    def discovered(self) -> bool:
        return self.sysid is not None

    def use_clock(self, source: Callable[[], float | None] | None) -> None:
        """Judge staleness on this clock of the vehicles (`Fleet.use_clock`: a lockstep simulator's
        confirmed time) instead of ground time scaled by the observed rate; None = back to that."""
        self._time_source = source

    def _vehicle_age_s(self, stamp_s: float | None) -> float | None:
        """Vehicle seconds since `stamp_s` on the clock source, None without one (or without a stamp)."""
        if self._time_source is None or stamp_s is None or (now := self._time_source()) is None:
            return None
        return now - stamp_s

    @property
    def link_ok(self) -> bool:
        """A HEARTBEAT from the vehicle arrived within `stale_timeout_s` of vehicle time.

        Measured on the vehicle's clock (ground age × observed clock rate) so that a sim at speed-up K,
        which also beats K times faster, is judged like a real vehicle; floored at `stale_floor_wall_s`.
        """
        age = self._vehicle_age_s(self._heartbeat.vehicle_s)
        if age is not None:
            return age < self.options.stale_timeout_s
        return self._clock() - self._heartbeat.ground_s < self._stale_wall_s()

    def _stale_wall_s(self) -> float:
        opts = self.options
        return max(opts.stale_timeout_s / max(self.vehicle_clock.rate(), 1e-3), opts.stale_floor_wall_s)

    @property
    def last_heard_s(self) -> float:
        """Ground time of the latest HEARTBEAT or LOCAL_POSITION_NED from the vehicle (-inf: never)."""
        return max(self._heartbeat.ground_s, self.telemetry.local_ground_s)

    @property
    def armed(self) -> bool:
        return self._heartbeat.armed

    @property
    def mode(self) -> FlightMode:
        return self._heartbeat.mode

    @property
    def unsigned_against_signed(self) -> bool:
        """No key here, but the vehicle signs: it will ignore everything this link sends."""
        return self.options.signing is None and self.codec.stats.signed_in > 0

    @property
    def heartbeat_repeated(self) -> bool:
        """The latest HEARTBEAT's mode and armed flag repeat the one before (not a lone contradiction)."""
        return self._confirmation.repeated

    @property
    def custom_mode(self) -> int:
        return self._heartbeat.custom_mode

    @property
    def healthy(self) -> bool:
        """Discovered, heartbeat fresh, and LOCAL_POSITION_NED arriving."""
        tel = self.telemetry
        stamp = tel.local_time_ms / 1000.0 if tel.local_time_ms is not None else None
        age = self._vehicle_age_s(stamp)
        fresh = age < self.options.stale_timeout_s if age is not None else \
            self._clock() - tel.local_ground_s < self._stale_wall_s()
        return self.discovered and self.link_ok and fresh

    def vehicle_time_s(self) -> float | None:
        """This vehicle's clock now (extrapolated from time_boot_ms), None before any stamped message."""
        if not self.vehicle_clock.has_samples:
            return None
        return self.vehicle_clock.estimate(self._clock())

    def state(self) -> VehicleState | None:
        """The latest telemetry as a value; None until discovered. NaN position until the first LPN."""
        if self.sysid is None:
            return None
        tel = self.telemetry
        return VehicleState(
            sysid=self.sysid,
            time_s=tel.local_time_ms / 1000.0 if tel.local_time_ms is not None else math.nan,
            position_ned_m=vec3(tel.position_ned_m, "position_ned_m"),
            velocity_ned_m_s=vec3(tel.velocity_ned_m_s, "velocity_ned_m_s"),
            armed=self._heartbeat.armed,
            mode=self._heartbeat.mode,
            landed_state=tel.landed_state,
            link_ok=self.link_ok,
            age_s=self._clock() - tel.local_ground_s,
        )

    # ------------------------------------------------------------------ send path
    def _send(self, frame: bytes) -> bool:
        if self._transport is None:
            raise LinkError(f"{self.name}: link is not open")
        if self._taps:
            self._tap("out", frame)
        return self._transport.send(frame)

    def send_frame(self, frame: bytes) -> bool:
        """Send one already encoded frame (from `self.codec`); False if there is no peer yet."""
        return self._send(frame)

    async def _reconnect(self) -> None:
        """TCP (ArduPilot SITL SERIAL0): the peer went away; try to connect again, quietly."""
        try:
            transport = await open_transport(self.endpoint, self._on_bytes)
        except LinkError as exc:
            logger.debug("%s: reconnect failed: %s", self.name, exc)
            return
        self.codec.drop_partial()
        if self._transport is not None:
            self._transport.close()
        self._transport = transport
        logger.info("%s: TCP reconnected", self.name)

    async def _heartbeat_loop(self) -> None:
        while True:
            if isinstance(self._transport, TcpTransport) and self._transport.lost:
                await self._reconnect()
            # udpin has no peer until the vehicle spoke; send() then just returns False
            self._send(self.codec.heartbeat_gcs())
            ok = self.link_ok
            if ok != self._was_ok and self.discovered:
                log = logger.info if ok else logger.warning
                news = "up" if ok else f"STALE (no HEARTBEAT for {self.options.stale_timeout_s} vehicle s)"
                log("%s: link %s", self.name, news)
            self._was_ok = ok
            # the period is on the vehicle's clock: a sim at speed-up K hears us K times per wall second
            rate = max(self.vehicle_clock.rate(), 1.0)
            await asyncio.sleep(max(self.options.heartbeat_period_s / rate, 0.02))

    def _require_vehicle(self) -> tuple[int, Flavour]:
        if self.sysid is None or self.flavour is None:
            raise LinkError(f"{self.name}: no vehicle discovered yet")
        return self.sysid, self.flavour

    def send_setpoint(self, setpoint: Setpoint) -> bool:
        """Send one SET_POSITION_TARGET_LOCAL_NED now (sync, never awaits); False if there is no peer yet."""
        if setpoint.sysid != self.sysid:
            raise ValueError(f"{self.name}: setpoint addressed to sysid {setpoint.sysid}")
        return self.send_target(_as_seq(setpoint.position_ned_m), _as_seq(setpoint.velocity_ned_m_s),
                                _as_seq(setpoint.acceleration_ned_m_s2), setpoint.yaw_rad)

    def send_target(self, position_ned_m: Sequence[float] | None, velocity_ned_m_s: Sequence[float] | None,
                    acceleration_ned_m_s2: Sequence[float] | None, yaw_rad: float | None = None) -> bool:
        """`send_setpoint` from already validated finite float triples (the control loop's fast path)."""
        sysid, flavour = self._require_vehicle()
        mask = flavour.setpoint_type_mask(position_ned_m is not None, velocity_ned_m_s is not None,
                                          acceleration_ned_m_s2 is not None, yaw_rad is not None)
        frame = self.codec.set_position_target_local_ned(
            sysid,
            time_boot_ms=int((self._clock() - self._opened_s) * 1000),
            type_mask=mask,
            position_ned_m=position_ned_m,
            velocity_ned_m_s=velocity_ned_m_s,
            acceleration_ned_m_s2=acceleration_ned_m_s2,
            yaw_rad=yaw_rad,
        )
        return self._send(frame)

    # ------------------------------------------------------------------ waiting
    def _register(self, predicate: Callable[[Message], bool]) -> Waiter:
        waiter = Waiter(predicate, asyncio.get_running_loop().create_future())
        self._waiters.append(waiter)
        return waiter

    def _unregister(self, waiter: Waiter) -> None:
        with contextlib.suppress(ValueError):
            self._waiters.remove(waiter)
        if not waiter.future.done():
            waiter.future.cancel()

    async def wait_for(self, predicate: Callable[[], bool], timeout_s: float, *, poll_s: float = 0.1) -> bool:
        """Wait until `predicate()` holds; False on timeout (ground seconds).

        Checked after every message from the vehicle and every `poll_s`, so conditions that become
        true through silence (`not link.link_ok`) are seen too.
        """
        if predicate():
            return True
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        waiter = self._register(lambda _msg: predicate())
        try:
            while (remaining := deadline - loop.time()) > 0:
                done, _ = await asyncio.wait({waiter.future}, timeout=min(remaining, poll_s))
                if done:
                    waiter.future.result()  # re-raises a predicate's exception
                    return True
                if predicate():
                    return True
            return predicate()
        finally:
            self._unregister(waiter)

    async def wait_discovered(self, timeout_s: float) -> int:
        """The vehicle's sysid once its first HEARTBEAT arrived; LinkError naming the endpoint on timeout."""
        if not await self.wait_for(lambda: self.sysid is not None, timeout_s):
            raise LinkError(
                f"{self.endpoint.url}: no HEARTBEAT from an autopilot (compid 1) within {timeout_s} s"
                + signing_hint(self.codec.stats)
            )
        assert self.sysid is not None
        return self.sysid


def _as_seq(value: np.ndarray | None) -> Sequence[float] | None:
    return None if value is None else [float(v) for v in value]

