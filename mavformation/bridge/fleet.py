"""N vehicle links as one fleet: discovery mapped to formation indices, health, batched commands, clock.

Formation index i (0..N-1) is the position of a sysid in the mission's `expected_sysids`; links are
matched to indices by the sysid their vehicle announces, so the endpoint order does not matter.
Batched operations run on all (or some) vehicles concurrently and, if any fails, raise one
`FleetCommandError` listing every failure after every vehicle was tried. The safety commands (`hold`,
`land`, `set_mode`) take a ground-time `deadline_s` and a `silent_s`: a vehicle nothing has been heard
from for `silent_s` ground seconds is reported unreachable instead of being waited for.

Frames. Each vehicle reports LOCAL_NED from its own EKF origin; once `use_frames` is given each vehicle's
origin in a common frame (`origins.learn_frames`), `snapshot` and `tracks` are in that frame and every
setpoint sent is mapped back into the vehicle's own — a translation per vehicle, nothing else changes.

The vehicles' clock (`vehicle_time_s`) is extrapolated from their telemetry, unless `use_clock` gave the
fleet a better source — a lockstep simulator's confirmed time, which is the vehicles' clock exactly.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
import statistics
import time
from collections.abc import Awaitable, Callable, Iterable, Mapping, Sequence
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from mavformation.bridge.codec import message_name
from mavformation.bridge.endpoints import Endpoint, expand_endpoints
from mavformation.bridge.flavour import Flavour
from mavformation.bridge.link import Tap, VehicleLink
from mavformation.bridge.link_types import LinkOptions
from mavformation.bridge.shared import SharedUdpEndpoint
from mavformation.bridge.telemetry import PositionTrack
from mavformation.errors import CommandError, LinkError
from mavformation.state import FlightMode, LandedState, Setpoint, VehicleState

FloatArray = NDArray[np.float64]
T = TypeVar("T")

logger = logging.getLogger(__name__)


class FleetCommandError(CommandError):
    """A batched operation failed on some vehicles.

    Attributes:
        operation:  what was attempted, e.g. "set_mode(OFFBOARD)".
        failures:   formation index -> the exception of that vehicle.
        succeeded:  formation indices on which it worked.
    """

    def __init__(self, operation: str, failures: Mapping[int, Exception], succeeded: Sequence[int],
                 sysids: Sequence[int]) -> None:
        self.operation = operation
        self.failures = dict(failures)
        self.succeeded = tuple(succeeded)
        total = len(self.failures) + len(self.succeeded)
        parts = "; ".join(f"#{i} sysid {sysids[i]}: {exc}" for i, exc in sorted(self.failures.items()))
        super().__init__(f"{operation} failed on {len(self.failures)} of {total} vehicles: {parts}")


class Fleet:
    """Links to the vehicles of one formation. Build with `await Fleet.open(...)`."""

    def __init__(
        self, links_by_index: Sequence[VehicleLink], clock: Callable[[], float] = time.monotonic
    ) -> None:
        sysids = [link.sysid for link in links_by_index]
        if any(s is None for s in sysids):
            raise LinkError("Fleet: every link must have discovered its vehicle")
        self._links = list(links_by_index)
        self.sysids: tuple[int, ...] = tuple(s for s in sysids if s is not None)
        self._index = {s: i for i, s in enumerate(self.sysids)}
        self._clock = clock
        self._clock_ref: int | None = None
        self._clock_offset_s = 0.0
        self._clock_last_s = -math.inf
        self._clock_source: Callable[[], float | None] | None = None
        self._origins_ned_m: FloatArray | None = None  # (N, 3) each vehicle's LOCAL_NED zero, common frame

    # ------------------------------------------------------------------ lifecycle
    @classmethod
    async def open(
        cls,
        endpoints: str | Sequence[str],
        expected_sysids: Sequence[int],
        *,
        flavour: str | Flavour = "auto",
        options: LinkOptions | None = None,
        discovery_timeout_s: float = 10.0,
        message_rates_hz: Mapping[int, float] | None = None,
        tap: Tap | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> Fleet:
        """Open one link per endpoint, discover the vehicles and map them to formation indices.

        `endpoints` is a template (`udpin://0.0.0.0:{14540+i}`), a comma-separated string or a list,
        with one endpoint per expected sysid - or ONE endpoint that every vehicle uses (PX4's GCS
        port `udpin://0.0.0.0:14550`, a radio, mavlink-router), demultiplexed by sysid; vehicles listed
        with the same endpoint share it the same way (two radios of four vehicles each).
        `message_rates_hz` (message id -> Hz) is requested on every link with SET_MESSAGE_INTERVAL after
        discovery; a refusal is logged, not fatal. Raises LinkError naming the endpoints that stayed
        silent and the sysids that are missing or unexpected.
        """
        expected = list(expected_sysids)
        if not expected:
            raise ValueError("Fleet.open: expected_sysids is empty")
        bad = [s for s in expected if not 1 <= s <= 255]
        if bad or len(set(expected)) != len(expected):
            raise ValueError(f"Fleet.open: expected_sysids must be distinct ids in 1..255, got {expected}")
        links = _make_links(endpoints, expected, flavour, options, clock)
        try:
            for link in links:
                await link.open()
                if tap is not None:
                    link.add_tap(tap)
            found = await asyncio.gather(*(link.wait_discovered(discovery_timeout_s) for link in links),
                                         return_exceptions=True)
            ordered = _match(expected, links, found)
            if signers := [link.sysid for link in ordered if link.unsigned_against_signed]:
                raise LinkError(f"the vehicles require signing: sysids {signers} sign their MAVLink 2 frames "
                                "and ignore unsigned commands; give the fleet key with --signing-key FILE")
        except BaseException:
            for link in links:
                await link.close()
            raise
        fleet = cls(ordered, clock)
        await fleet._request_rates(message_rates_hz or {})
        return fleet

    async def close(self) -> None:
        for link in self._links:
            await link.close()

    async def __aenter__(self) -> Fleet:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def _request_rates(self, rates_hz: Mapping[int, float]) -> None:
        """The flavour's connect-time streams merged with `rates_hz`; refusals are logged, not fatal."""

        async def one(link: VehicleLink) -> None:
            defaults = link.flavour.default_message_rates_hz if link.flavour is not None else {}
            skip = link.flavour.unratable_messages if link.flavour is not None else frozenset()
            refused = []
            for message_id, rate_hz in {**defaults, **rates_hz}.items():
                if message_id in skip:
                    continue
                try:
                    await link.set_message_interval(message_id, rate_hz)
                except CommandError as exc:
                    refused.append(f"{message_name(message_id)} at {rate_hz} Hz: {exc}")
            if refused:
                raise LinkError("; ".join(refused))

        try:
            await self._each("set_message_interval", one)
        except FleetCommandError as exc:
            logger.warning("%s", exc)

    # ------------------------------------------------------------------ lookup and state
    def __len__(self) -> int:
        return len(self._links)

    def link(self, index: int) -> VehicleLink:
        return self._links[index]

    def index_of(self, sysid: int) -> int:
        try:
            return self._index[sysid]
        except KeyError:
            raise ValueError(f"sysid {sysid} is not in this fleet {self.sysids}") from None

    def add_tap(self, tap: Tap) -> None:
        for link in self._links:
            link.add_tap(tap)

    def use_frames(self, origins_ned_m: FloatArray) -> None:
        """Each vehicle's LOCAL_NED zero (row i: formation index i) in the common frame positions and
        setpoints are to be in from now on."""
        origins = np.array(origins_ned_m, dtype=np.float64)
        if origins.shape != (len(self._links), 3) or not np.isfinite(origins).all():
            raise ValueError(f"Fleet.use_frames: expected finite ({len(self._links)}, 3) origins, "
                             f"got {origins.tolist()}")
        self._origins_ned_m = origins

    def snapshot(self) -> dict[int, VehicleState]:
        """Latest state of every vehicle, keyed by formation index (no await, no I/O)."""
        out: dict[int, VehicleState] = {}
        origins = self._origins_ned_m
        for i, link in enumerate(self._links):
            state = link.state()
            assert state is not None  # every fleet link is discovered
            if origins is not None:
                state = dataclasses.replace(state, position_ned_m=state.position_ned_m + origins[i])
            out[i] = state
        return out

    def last_heard_s(self) -> float:
        """Ground time of the latest HEARTBEAT or position from any vehicle (-inf: none yet)."""
        return max(link.last_heard_s for link in self._links)

    def record_tracks(self) -> None:
        """From now on keep every position sample of every vehicle (`tracks`)."""
        for link in self._links:
            if link.telemetry.track is None:
                link.telemetry.track = PositionTrack()

    def tracks(self) -> list[FloatArray]:
        """Per formation index, the (K, 5) position samples recorded since `record_tracks` (see
        `PositionTrack.samples`); empty arrays when not recording."""
        out = []
        for i, link in enumerate(self._links):
            samples = link.telemetry.track.samples() if link.telemetry.track is not None else np.zeros((0, 5))
            if self._origins_ned_m is not None:
                samples[:, 2:5] += self._origins_ned_m[i]
            out.append(samples)
        return out

    def unhealthy(self) -> list[int]:
        """Formation indices whose heartbeat is stale or whose LOCAL_POSITION_NED stopped."""
        return [i for i, link in enumerate(self._links) if not link.healthy]

    async def wait_healthy(self, timeout_s: float) -> None:
        """Wait until every vehicle is healthy; LinkError naming the others (and why) on timeout."""
        ok = await asyncio.gather(*(_wait_healthy(link, timeout_s) for link in self._links))
        if all(ok):
            return
        reasons = []
        for i, link in enumerate(self._links):
            if not link.healthy:
                why = "HEARTBEAT stale" if not link.link_ok else "no LOCAL_POSITION_NED"
                reasons.append(f"#{i} sysid {link.sysid} @ {link.endpoint.url}: {why}")
        raise LinkError(f"fleet not healthy after {timeout_s} s: " + "; ".join(reasons))

    # ------------------------------------------------------------------ the vehicles' clock
    def vehicle_time_s(self) -> float:
        """The vehicles' clock now, in seconds: a reference vehicle's time_boot, extrapolated at its rate.

        The reference is the first healthy vehicle in formation order; if it goes stale the next one
        continues the same timeline (offset so the value never jumps back). A sim at speed-up K makes
        this advance K seconds per wall second. ValueError before any vehicle sent a stamped message.
        """
        if self._clock_source is not None and (source := self._clock_source()) is not None:
            self._clock_last_s = max(source, self._clock_last_s)
            return self._clock_last_s
        candidates = [i for i, link in enumerate(self._links) if link.vehicle_clock.has_samples]
        if not candidates:
            raise ValueError("Fleet.vehicle_time_s: no vehicle has sent time_boot_ms yet")
        healthy = [i for i in candidates if self._links[i].link_ok] or candidates
        ref = self._clock_ref if self._clock_ref in healthy else healthy[0]
        estimate = self._links[ref].vehicle_clock.estimate(self._clock())
        if ref != self._clock_ref:
            if self._clock_ref is not None:
                self._clock_offset_s = self._clock_last_s - estimate
                logger.info("fleet clock now follows sysid %d", self.sysids[ref])
            self._clock_ref = ref
        value = max(estimate + self._clock_offset_s, self._clock_last_s)
        self._clock_last_s = value
        return value

    def use_clock(self, source: Callable[[], float | None] | None) -> None:
        """Read the vehicles' clock from `source` (None while it has no value yet) instead of extrapolating
        telemetry, and judge every link's staleness on it; `None` goes back to telemetry. The value
        never moves backwards. Only for a clock all vehicles share (a simulator's)."""
        self._clock_source = source
        for link in self._links:
            link.use_clock(source)

    def vehicle_clock_rate(self) -> float:
        """Median vehicle seconds per ground second over the fleet (the sim's speed-up factor)."""
        rates = [link.vehicle_clock.rate() for link in self._links if link.vehicle_clock.has_samples]
        return statistics.median(rates) if rates else 1.0

    async def sleep_vehicle_s(self, duration_s: float, *, stall_timeout_wall_s: float = 5.0) -> None:
        """Sleep `duration_s` seconds of vehicle time (polling the clock, so rate changes are followed).

        LinkError if the vehicles' clock does not move for `stall_timeout_wall_s` ground seconds (every
        vehicle silent), instead of sleeping forever.
        """
        start = last = self.vehicle_time_s()
        last_move = self._clock()
        while (left := duration_s - ((now := self.vehicle_time_s()) - start)) > 0:
            if now > last:
                last, last_move = now, self._clock()
            elif self._clock() - last_move > stall_timeout_wall_s:
                raise LinkError(f"the vehicles' clock stopped at {now:.3f} s for {stall_timeout_wall_s} s")
            await asyncio.sleep(min(left / max(self.vehicle_clock_rate(), 1e-3), 0.05))

    # ------------------------------------------------------------------ setpoints
    def send_setpoints(self, setpoints: Iterable[Setpoint]) -> int:
        """Send each setpoint to its vehicle by sysid (sync sendto); returns how many went out."""
        sent = 0
        for sp in setpoints:
            index = self.index_of(sp.sysid)
            own = sp
            if self._origins_ned_m is not None and sp.position_ned_m is not None:
                own = dataclasses.replace(sp, position_ned_m=sp.position_ned_m - self._origins_ned_m[index])
            sent += self._links[index].send_setpoint(own)
        return sent

    def send_targets(self, position_ned_m: FloatArray, velocity_ned_m_s: FloatArray,
                     acceleration_ned_m_s2: FloatArray) -> int:
        """One position+velocity+acceleration setpoint per vehicle, row i to formation index i.

        The control loop's fast path: (N, 3) arrays checked once, no `Setpoint` objects per tick.
        """
        block = np.stack([position_ned_m, velocity_ned_m_s, acceleration_ned_m_s2], axis=1)
        if block.shape != (len(self._links), 3, 3):
            raise ValueError(f"Fleet.send_targets: expected 3 arrays of shape ({len(self._links)}, 3), "
                             f"got {block.shape[:1] + block.shape[2:]}")
        if not np.all(np.isfinite(block)):
            raise ValueError(f"Fleet.send_targets: non-finite setpoint {block.tolist()}")
        if self._origins_ned_m is not None:
            block[:, 0] -= self._origins_ned_m
        sent = 0
        for link, (pos, vel, acc) in zip(self._links, block.tolist(), strict=True):
            sent += link.send_target(pos, vel, acc)
        return sent

    async def enter_offboard(
        self,
        setpoints: Callable[[], Sequence[Setpoint]],
        *,
        prime_s: float = 1.0,
        rate_hz: float = 20.0,
        indices: Sequence[int] | None = None,
    ) -> None:
        """The stream-first rule: stream `setpoints()` at `rate_hz` (vehicle time) for `prime_s`, then
        request OFFBOARD (PX4) / GUIDED (ArduPilot) while still streaming.

        Streaming stops when this returns: the caller's control loop must take over at once (PX4 falls
        out of OFFBOARD after COM_OF_LOSS_T = 1 s without setpoints).
        """
        if rate_hz <= 2.0:
            raise ValueError(f"enter_offboard: rate_hz must be > 2 Hz (PX4 minimum), got {rate_hz}")
        stop = asyncio.Event()

        async def stream() -> None:
            while not stop.is_set():
                self.send_setpoints(setpoints())
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), 1.0 / rate_hz / max(self.vehicle_clock_rate(), 1e-3))

        task = asyncio.create_task(stream(), name="offboard priming stream")
        try:
            await self.sleep_vehicle_s(prime_s)
            await self.set_mode(FlightMode.OFFBOARD, indices)
        finally:
            stop.set()
            await task

    # ------------------------------------------------------------------ batched commands
    async def _each(self, operation: str, action: Callable[[VehicleLink], Awaitable[object]],
                    indices: Sequence[int] | None = None) -> None:
        chosen = list(range(len(self._links))) if indices is None else list(indices)
        results = await asyncio.gather(*(action(self._links[i]) for i in chosen), return_exceptions=True)
        failures: dict[int, Exception] = {}
        for i, result in zip(chosen, results, strict=True):
            if isinstance(result, BaseException):
                if not isinstance(result, Exception):
                    raise result  # cancellation / KeyboardInterrupt go through untouched
                failures[i] = result
        if failures:
            succeeded = [i for i in chosen if i not in failures]
            raise FleetCommandError(operation, failures, succeeded, self.sysids)

    async def set_mode(self, mode: FlightMode, indices: Sequence[int] | None = None, *,
                       deadline_s: float | None = None, silent_s: float | None = None) -> None:
        await self._each(f"set_mode({mode.name})", lambda link: self._unless_silent(
            link, link.set_mode(mode, deadline_s=deadline_s), silent_s), indices)

    async def _unless_silent(self, link: VehicleLink, work: Awaitable[T], silent_s: float | None) -> T:
        """`work`, given up (LinkError "unreachable") once nothing was heard from `link` for `silent_s`."""
        if silent_s is None:
            return await work
        task = asyncio.ensure_future(work)
        try:
            while True:
                done, _ = await asyncio.wait({task}, timeout=0.05)
                if done:
                    return task.result()
                quiet = self._clock() - link.last_heard_s
                if quiet > silent_s:
                    raise LinkError(f"{link.name}: unreachable (nothing heard for {quiet:.1f} s)")
        finally:
            if not task.done():
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await task

    async def arm(self, indices: Sequence[int] | None = None) -> None:
        await self._each("arm", lambda link: link.arm(), indices)

    async def disarm(self, indices: Sequence[int] | None = None, *, force: bool = False) -> None:
        await self._each("disarm", lambda link: link.disarm(force=force), indices)

    async def hold(self, indices: Sequence[int] | None = None, *, deadline_s: float | None = None,
                   silent_s: float | None = None) -> None:
        await self._each("hold", lambda link: self._unless_silent(
            link, link.hold(deadline_s=deadline_s), silent_s), indices)

    async def takeoff(self, altitude_m: float, *, timeout_s: float = 60.0, tolerance_m: float = 0.3,
                      indices: Sequence[int] | None = None) -> None:
        """Take every vehicle off to `altitude_m` above its start point and wait until it is there.

        `timeout_s` is in vehicle seconds (converted with the observed clock rate).
        """

        async def one(link: VehicleLink) -> None:
            start_down = float(link.telemetry.position_ned_m[2])
            if math.isnan(start_down):
                raise LinkError(f"{link.name}: no LOCAL_POSITION_NED yet, cannot take off")
            await link.takeoff(altitude_m)

            def reached() -> bool:
                return start_down - float(link.telemetry.position_ned_m[2]) >= altitude_m - tolerance_m

            wall_s = timeout_s / max(self.vehicle_clock_rate(), 1e-3)
            if not await link.wait_for(reached, wall_s):
                height = start_down - float(link.telemetry.position_ned_m[2])
                raise LinkError(f"{link.name}: at {height:.2f} m of {altitude_m} m after {timeout_s} s")

        await self._each(f"takeoff({altitude_m} m)", one, indices)

    async def land(self, *, wait: bool = False, timeout_s: float = 60.0,
                   indices: Sequence[int] | None = None, deadline_s: float | None = None,
                   silent_s: float | None = None) -> None:
        """Land every vehicle where it is; with `wait`, until each reports ON_GROUND or disarms
        (`timeout_s` vehicle seconds); `deadline_s`/`silent_s` bound the LAND command itself."""

        async def one(link: VehicleLink) -> None:
            await self._unless_silent(link, link.land(deadline_s=deadline_s), silent_s)
            if not wait:
                return

            def down() -> bool:
                return link.telemetry.landed_state is LandedState.ON_GROUND or not link.armed

            if not await link.wait_for(down, timeout_s / max(self.vehicle_clock_rate(), 1e-3)):
                raise LinkError(f"{link.name}: still {link.telemetry.landed_state.name} after {timeout_s} s")

        await self._each("land", one, indices)


def _make_links(endpoints: str | Sequence[str], expected: Sequence[int], flavour: str | Flavour,
                options: LinkOptions | None, clock: Callable[[], float]) -> list[VehicleLink]:
    """One link per vehicle; vehicles given the same endpoint - or ONE endpoint for all (a radio, a
    router) - share it, demultiplexed by sysid."""
    one = endpoints if isinstance(endpoints, str) and "{" not in endpoints and "," not in endpoints \
        else endpoints[0] if not isinstance(endpoints, str) and len(endpoints) == 1 else None
    parsed = [Endpoint.parse(one)] * len(expected) if one is not None \
        else expand_endpoints(endpoints, len(expected), repeats=True)
    shared = {ep: SharedUdpEndpoint(ep) for ep in parsed if parsed.count(ep) > 1}
    return [VehicleLink(ep, flavour=flavour, options=options, clock=clock, expected_sysid=s,
                        shared=shared[ep]) if ep in shared
            else VehicleLink(ep, flavour=flavour, options=options, clock=clock)
            for ep, s in zip(parsed, expected, strict=True)]


async def _wait_healthy(link: VehicleLink, timeout_s: float) -> bool:
    return await link.wait_for(lambda: link.healthy, timeout_s)


def _on(urls: list[str]) -> str:
    """'URL: ' or 'N endpoints (URL, ...): ' before a problem seen on them ('' for a fleet-wide one)."""
    named = [u for u in urls if u]
    if not named:
        return ""
    return f"{named[0]}: " if len(named) == 1 else f"{len(named)} endpoints ({', '.join(named)}): "


def _match(expected: Sequence[int], links: Sequence[VehicleLink],
           found: Sequence[int | BaseException]) -> list[VehicleLink]:
    """Order the links by formation index; LinkError listing every mismatch, alike ones grouped."""
    problems: dict[str, list[str]] = {}  # what went wrong -> the endpoints it went wrong on ("" for none)

    def problem(what: str, url: str = "") -> None:
        problems.setdefault(what, []).append(url)

    by_sysid: dict[int, VehicleLink] = {}
    for link, result in zip(links, found, strict=True):
        url = link.endpoint.url
        if isinstance(result, BaseException):
            if not isinstance(result, Exception):
                raise result
            text = str(result)
            problem(*((text.removeprefix(f"{url}: "), url) if text.startswith(f"{url}: ") else (text,)))
            continue
        if result in by_sysid:
            problem(f"sysid {result} seen on both {by_sysid[result].endpoint.url} and {url}")
        elif result not in expected:
            problem(f"unexpected sysid {result} (expected {list(expected)})", url)
        by_sysid.setdefault(result, link)
    missing = [s for s in expected if s not in by_sysid]
    if missing and not problems:
        problem(f"sysids {missing} not found")
    if problems:
        raise LinkError("fleet discovery failed: "
                        + "; ".join(_on(urls) + what for what, urls in problems.items()))
    return [by_sysid[s] for s in expected]
