"""One asyncio process simulating N vehicles: links, a sim clock with speed-up, one vectorized physics tick.

Physics runs in one fleet frame about ``SimConfig.origin``. Each vehicle reports LOCAL_POSITION_NED (and
takes LOCAL_NED setpoints) relative to its own EKF origin, ``SimConfig.local_origin_ned_m[i]`` in the fleet
frame, announced by GPS_GLOBAL_ORIGIN — as real PX4 and ArduPilot vehicles, each booted at its own spot,
do; zeros (the default) give every vehicle the fleet origin. Each vehicle's home is where it spawned (on
the ground, z = 0 is the origin altitude).

Time: sim time = K × wall time (``speedup`` K). Physics runs in fixed steps of ``physics_dt_s`` sim
seconds; each wall tick runs as many steps as sim time has advanced, capped, so when the CPU cannot keep
up sim time falls behind instead of the steps growing: the achieved real-time factor is measured and
logged, and reported in ``stats()``. Telemetry frames carry the sim time of the step they describe.

Lockstep (``enable_lockstep``): sim time also never passes the latest *grant* ("you may run to sim time
T", ``grant``), so a ground station that is late stops the vehicles' clock instead of letting them fly on
without it, as PX4 and ArduPilot SITL wait for their physics simulators. The last step before a grant is
shortened to land on it exactly; each time the sim stops at a grant it calls ``on_blocked(T)`` once. The
grants arrive outside MAVLink (the CLI reads them from stdin), so nothing on the vehicles' links changes.
``release_lockstep`` returns to free running (the ground went away).

In lockstep the I/O is batched per burst, which is what keeps a busy machine's scheduler out of the loop:
while the sim waits at a grant its UDP sockets are not read (what arrives waits in the kernel and is read
right after the next grant, at the same sim time), and what it sends during a burst goes out in one go
before it reports the stop — so the ground wakes once per tick instead of once per datagram.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import heapq
import itertools
import logging
import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import failsafes
from .autopilot import Autopilot
from .dynamics import PHYSICS_DT_S, PointMassFleet
from .flavour import DYNAMICS, Dynamics, flavour_named
from .geo import GeoOrigin
from .link import Address, ImpairedPath, Impairment, Link, RadioLink, RadioPort, TcpLink, UdpLink, path_pair
from .signing import VehicleSigning
from .telemetry import Telemetry

log = logging.getLogger(__name__)
HOST = "127.0.0.1"
AUTOPILOT_EVERY = 1  # autopilot state machines run every physics step (50 Hz sim)
REBIND_WALL_S = 3.0  # a link's ground silent this long (wall) may be replaced by a new one
RESYNC_WALL_S = 0.5  # a backlog longer than this (wall) is dropped: sim time falls behind instead
_GRANT_EPS_S = 1e-9  # a step shorter than this to the grant counts as having reached it
_GRANT_POLL_S = 0.25  # while blocked at a grant, wake this often (wall) to notice a stop


@dataclass(frozen=True, slots=True)
class SimConfig:
    """Everything a sim run needs. Ports: 0 = let the OS pick (the chosen ones are in ``endpoints()``)."""

    count: int
    origin: GeoOrigin
    spawn_ned_m: np.ndarray  # (count, 3), z = 0 on the ground
    spawn_yaw_rad: np.ndarray  # (count,)
    flavour: str = "px4"
    dynamics: Dynamics = "ideal"  # the vehicle model (flavour.DYNAMICS)
    speedup: float = 1.0
    offboard_bind_base: int = 14580  # vehicle i binds base + i (0 = ephemeral)
    offboard_remote_base: int = 14540  # ... and sends to remote base + i until it hears a partner
    gcs_bind_base: int = 18570  # GCS link binds base + i (0 = ephemeral) ...
    gcs_remote_port: int = 14550  # ... and sends to this port; 0 disables the GCS link
    tcp_base: int = 5760  # ArduPilot flavour: TCP 5760 + 10 i; -1 disables
    up: tuple[Impairment, ...] = ()  # per vehicle; empty = clear
    down: tuple[Impairment, ...] = ()
    seed: int = 0
    physics_dt_s: float = PHYSICS_DT_S
    sysid_base: int = 1
    # one UDP port for the whole fleet instead of the offboard links (a radio / mavlink-router): it sends
    # to radio_remote_port (0 = no radio) and binds radio_bind_port (0 = ephemeral)
    radio_remote_port: int = 0
    radio_bind_port: int = 0
    params: tuple[tuple[int | None, str, float], ...] = ()  # (vehicle or None = all, name, value) at start
    local_origin_ned_m: np.ndarray | None = None  # (count, 3) each vehicle's EKF origin; None = fleet origin
    signing_key: bytes | None = None  # every vehicle's MAVLink 2 signing key (SETUP_SIGNING may change it)

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ValueError(f"count must be >= 1, got {self.count}")
        if not self.speedup > 0.0:
            raise ValueError(f"speedup must be > 0, got {self.speedup}")
        if self.dynamics not in DYNAMICS:
            raise ValueError(f"dynamics must be one of {', '.join(DYNAMICS)}, got {self.dynamics!r}")
        spawn = np.array(self.spawn_ned_m, dtype=np.float64)
        if spawn.shape != (self.count, 3):
            raise ValueError(f"spawn_ned_m must have shape ({self.count}, 3), got {spawn.shape}")
        spawn.setflags(write=False)
        object.__setattr__(self, "spawn_ned_m", spawn)
        yaw = np.array(self.spawn_yaw_rad, dtype=np.float64).reshape(self.count)
        yaw.setflags(write=False)
        object.__setattr__(self, "spawn_yaw_rad", yaw)
        origins = np.zeros((self.count, 3)) if self.local_origin_ned_m is None else \
            np.array(self.local_origin_ned_m, dtype=np.float64)
        if origins.shape != (self.count, 3) or not np.isfinite(origins).all():
            raise ValueError(f"local_origin_ned_m must be finite with shape ({self.count}, 3)")
        origins.setflags(write=False)
        object.__setattr__(self, "local_origin_ned_m", origins)
        for imps in (self.up, self.down):
            if imps and len(imps) != self.count:
                raise ValueError("impairments must be given for every vehicle or none")


@dataclass(slots=True)
class _Clock:
    speedup: float
    wall0: float
    sim_s: float = 0.0
    lag_log_wall: float = 0.0
    samples: list[tuple[float, float]] = field(default_factory=list)


@dataclass(slots=True)
class _Lockstep:
    """Grants received, where the sim stopped, and how long it waited for the ground (wall seconds)."""

    on: bool = False
    granted_s: float = 0.0
    acked_s: float = -math.inf  # the grant last reported through on_blocked
    grants: int = 0
    waits: int = 0
    wait_wall_s: float = 0.0
    on_blocked: Callable[[float], None] | None = None
    event: asyncio.Event = field(default_factory=asyncio.Event)
    outgoing: list[tuple[Link, bytes]] = field(default_factory=list)  # sends held until the burst ends


class SimServer:
    """Create with a config, ``await start()``, then ``await run(stop_event)``."""

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.flavour = flavour_named(config.flavour)
        self.fleet = PointMassFleet(config.spawn_ned_m, config.spawn_yaw_rad)
        self.telemetry = Telemetry(self.fleet, config.origin, unix_epoch_s=time.time())
        self.autopilots = [
            Autopilot(
                i,
                self.flavour,
                self.fleet,
                config.origin,
                telemetry=self.telemetry,
                sysid=config.sysid_base + i,
                dynamics=config.dynamics,
            )
            for i in range(config.count)
        ]
        self.telemetry.autopilots = self.autopilots
        assert config.local_origin_ned_m is not None  # normalised by SimConfig
        self.telemetry.local_origin_ned_m = config.local_origin_ned_m
        for ap, local_origin in zip(self.autopilots, config.local_origin_ned_m, strict=True):
            ap.local_origin_ned_m = local_origin
        for vehicle, name, value in config.params:
            for ap in self.autopilots if vehicle is None else [self.autopilots[vehicle]]:
                ap.params.set(name, value)
                ap.retune()
        self.radio: RadioPort | None = None
        self.links: list[Link] = []
        self.vehicle_links: list[list[int]] = [[] for _ in range(config.count)]
        clear = Impairment()
        self.paths: list[tuple[ImpairedPath, ImpairedPath]] = [
            path_pair(
                i, config.seed, config.up[i] if config.up else clear, config.down[i] if config.down else clear
            )
            for i in range(config.count)
        ]
        self.counters: Counter[str] = Counter()
        self.signing = [VehicleSigning(config.signing_key, ap.counters) for ap in self.autopilots]
        self._delayed: list[tuple[float, int, bool, int, bytes, Address | None]] = []
        self._tie = itertools.count()
        self._tcp_servers: list[asyncio.base_events.Server] = []
        self._clock = _Clock(config.speedup, 0.0)
        self._lockstep = _Lockstep()
        self._steps = 0
        self._loop: asyncio.AbstractEventLoop | None = None

    # -- setup ---------------------------------------------------------------------------------------
    def _port(self, base: int, offset: int) -> int:
        return 0 if base == 0 else base + offset

    def _add_link(self, link: Link) -> None:
        self.links.append(link)
        self.vehicle_links[link.vehicle].append(link.row)

    async def start(self) -> None:
        """Bind every socket (raises OSError naming the port if one is taken)."""
        self._loop = loop = asyncio.get_running_loop()
        cfg = self.config
        self._clock.wall0 = loop.time()
        if cfg.radio_remote_port:
            self.radio = RadioPort(bind=(HOST, cfg.radio_bind_port),
                                   default_remote=(HOST, cfg.radio_remote_port))
            loop.add_reader(self.radio.sock.fileno(), self._on_radio)
        for i, ap in enumerate(self.autopilots):
            specs: list[tuple[str, int, int]] = []
            if self.radio is not None:
                self._add_link(RadioLink(i, self.telemetry.add_link(i, ap.sysid, 0.0), ap.sysid, self.radio))
            else:
                offboard_bind = self._port(cfg.offboard_bind_base, i)
                specs.append(("offboard", offboard_bind, cfg.offboard_remote_base + i))
            if cfg.gcs_remote_port:
                specs.append(("gcs", self._port(cfg.gcs_bind_base, i), cfg.gcs_remote_port))
            for name, bind_port, remote_port in specs:
                row = self.telemetry.add_link(i, ap.sysid, 0.0)
                try:
                    link = UdpLink(
                        i, row, name, ap.sysid, bind=(HOST, bind_port), default_remote=(HOST, remote_port)
                    )
                except OSError as exc:
                    raise OSError(
                        exc.errno, f"vehicle {i} {name} link: cannot bind {HOST}:{bind_port}: {exc.strerror}"
                    ) from exc
                self._add_link(link)
                loop.add_reader(link.sock.fileno(), self._on_readable, link)
            if self.flavour.name == "ardupilot" and cfg.tcp_base >= 0:
                port = self._port(cfg.tcp_base, 10 * i)
                server = await loop.create_server(functools.partial(self._new_tcp, i), HOST, port)
                self._tcp_servers.append(server)

    def _new_tcp(self, vehicle: int) -> TcpLink:
        row = self.telemetry.add_link(vehicle, self.autopilots[vehicle].sysid, self._clock.sim_s)
        link = TcpLink(vehicle, row, self.autopilots[vehicle].sysid, self._on_tcp_data, self._on_tcp_close)
        self._add_link(link)
        return link

    def _on_tcp_close(self, link: TcpLink) -> None:
        self.telemetry.set_active(link.row, False)
        self.vehicle_links[link.vehicle].remove(link.row)

    def endpoints(self) -> dict[str, Any]:
        """The machine-readable description printed by the CLI once ready."""
        vehicles = []
        tcp_ports = [s.sockets[0].getsockname()[1] for s in self._tcp_servers]
        for i, ap in enumerate(self.autopilots):
            entry: dict[str, Any] = {
                "index": i,
                "sysid": ap.sysid,
                "compid": 1,
                "home": {"lat_deg": ap.home_lat_deg, "lon_deg": ap.home_lon_deg, "alt_m": ap.home_alt_m},
                "spawn_ned_m": [float(x) for x in self.config.spawn_ned_m[i]],
                "local_origin_ned_m": [float(x) for x in ap.local_origin_ned_m],
            }
            for row in self.vehicle_links[i]:
                link = self.links[row]
                if isinstance(link, UdpLink):
                    entry[link.name] = {
                        "bind": f"{HOST}:{link.bound[1]}",
                        "remote": f"{link.default_remote[0]}:{link.default_remote[1]}",
                    }
            port = self.config.radio_remote_port or self.config.offboard_remote_base + i
            entry["mavsdk_url"] = f"udpin://{HOST}:{port}"
            entry["tcp"] = f"{HOST}:{tcp_ports[i]}" if tcp_ports else None
            vehicles.append(entry)
        o = self.config.origin
        radio = None if self.radio is None else {
            "bind": f"{HOST}:{self.radio.bound[1]}", "remote": f"{HOST}:{self.radio.default_remote[1]}"}
        return {
            "event": "ready",
            "flavour": self.flavour.name,
            "speedup": self.config.speedup,
            "count": self.config.count,
            "signing": self.config.signing_key is not None,
            "origin": {"lat_deg": o.lat_deg, "lon_deg": o.lon_deg, "alt_m": o.alt_m},
            "radio": radio,
            "vehicles": vehicles,
        }

    # -- input ---------------------------------------------------------------------------------------
    def _on_readable(self, link: UdpLink) -> None:
        for data, addr in link.receive_all():
            self._arrive(link, data, addr)

    def _on_radio(self) -> None:
        radio = self.radio
        assert radio is not None
        for data, addr in radio.receive_all():
            radio.remote = addr  # answer whoever talks to the radio
            for link, frame in radio.route(data):
                self._arrive(link, frame, addr)

    def _on_tcp_data(self, link: TcpLink, data: bytes) -> None:
        self._process(link, data, None)

    def _arrive(self, link: Link, data: bytes, addr: Address | None) -> None:
        delay = self.paths[link.vehicle][1].delay_or_drop(self._clock.sim_s)
        if delay is None:
            return
        if delay > 0.0:
            heapq.heappush(
                self._delayed, (self._clock.sim_s + delay, next(self._tie), True, link.row, data, addr)
            )
            return
        self._process(link, data, addr)

    def _process(self, link: Link, data: bytes, addr: Address | None) -> None:
        ap = self.autopilots[link.vehicle]
        signing = self.signing[link.vehicle]
        for msg in link.parse(data, datagram=addr is not None):
            if msg.get_type() == "BAD_DATA":
                reason = str(getattr(msg, "reason", ""))
                self.counters["bad_crc" if "CRC" in reason else "bad_data"] += 1
                continue
            if not signing.admit(bytes(msg.get_msgbuf()), msg.get_msgId()):
                continue
            if isinstance(link, UdpLink) and addr is not None and not self._from_partner(link, addr):
                ap.counters["wrong_address"] += 1
                continue
            if msg.get_type() == "SETUP_SIGNING" and msg.target_system in (0, ap.sysid):
                signing.setup(msg)
                continue
            try:
                ap.handle(msg, link.row, self._clock.sim_s)
            except (ValueError, TypeError, AttributeError, OverflowError, KeyError, IndexError) as exc:
                self.counters["handler_errors"] += 1
                log.warning(
                    "vehicle %d: %s while handling %s: %s",
                    link.vehicle,
                    type(exc).__name__,
                    msg.get_type(),
                    exc,
                )
        self._flush(ap)

    def _from_partner(self, link: UdpLink, addr: Address) -> bool:
        """PX4's partner rule, bound: the first valid frame's sender becomes the link's partner (telemetry
        goes there); another sender is refused until the partner was silent for REBIND_WALL_S."""
        assert self._loop is not None  # set by start()
        now = self._loop.time()
        if addr != link.partner and link.partner is not None and now - link.partner_heard < REBIND_WALL_S:
            return False
        link.partner = link.remote = addr
        link.partner_heard = now
        return True

    def _signed(self, row: int, frame: bytes) -> bytes:
        return self.signing[self.links[row].vehicle].sign(frame, row)

    # -- output --------------------------------------------------------------------------------------
    def _flush(self, ap: Autopilot) -> None:
        if not ap.outbox:
            return
        for msg, row in ap.outbox:
            rows = self.vehicle_links[ap.index] if row is None else [row]
            for r in rows:
                if not self.links[r].closed:
                    self._send(r, self._signed(r, self.telemetry.frame(r, msg)))
        ap.outbox.clear()

    def _send(self, row: int, frame: bytes) -> None:
        link = self.links[row]
        delay = self.paths[link.vehicle][0].delay_or_drop(self._clock.sim_s)
        if delay is None:
            return
        if delay > 0.0:
            heapq.heappush(
                self._delayed, (self._clock.sim_s + delay, next(self._tie), False, row, frame, None)
            )
            return
        self._transmit(link, frame)

    def _transmit(self, link: Link, frame: bytes) -> None:
        if self._lockstep.on:
            self._lockstep.outgoing.append((link, frame))
        else:
            link.send(frame)

    def _flush_outgoing(self) -> None:
        out = self._lockstep.outgoing
        for link, frame in out:
            if not link.closed:
                link.send(frame)
        out.clear()

    def _release_delayed(self) -> None:
        now = self._clock.sim_s
        while self._delayed and self._delayed[0][0] <= now:
            _, _, incoming, row, data, addr = heapq.heappop(self._delayed)
            link = self.links[row]
            if link.closed:
                continue
            if incoming:
                self._process(link, data, addr)
            else:
                self._transmit(link, data)

    # -- the loop ------------------------------------------------------------------------------------
    def _physics_step(self, dt: float, end_s: float) -> None:
        """Advance by `dt` to sim time `end_s` (given exactly, so a step ending on a grant lands on it)."""
        self.fleet.step(dt)
        self._clock.sim_s = end_s
        self._steps += 1
        now = self._clock.sim_s
        if self._steps % AUTOPILOT_EVERY == 0:
            for ap in self.autopilots:
                ap.step(now)
                self._flush(ap)
        datagrams: dict[int, list[bytes]] = {}
        for row, frame in self.telemetry.due(now):
            datagrams.setdefault(row, []).append(self._signed(row, frame))
        for row, frames in datagrams.items():  # frames due together share one datagram, as PX4 does
            self._send(row, b"".join(frames))

    async def run(self, stop: asyncio.Event) -> None:
        """Run until ``stop`` is set."""
        loop = asyncio.get_running_loop()
        clock = self._clock
        k = clock.speedup
        dt = self.config.physics_dt_s
        max_steps = max(1, math.ceil(0.02 * k / dt))  # at most 20 ms of wall time worth of steps at once
        clock.wall0 = loop.time() - clock.sim_s / k
        clock.samples = [(loop.time(), clock.sim_s)]
        while not stop.is_set():
            target = (loop.time() - clock.wall0) * k
            limit = self._lockstep.granted_s if self._lockstep.on else math.inf
            for _ in range(max_steps):
                step = min(dt, limit - clock.sim_s)
                end = limit if step < dt else clock.sim_s + dt
                if step <= _GRANT_EPS_S or end > target + _GRANT_EPS_S:
                    break
                self._physics_step(step, end)
                self._release_delayed()
            if (loop.time() - clock.wall0) * k - clock.sim_s > max(4 * max_steps * dt, RESYNC_WALL_S * k):
                clock.wall0 = loop.time() - clock.sim_s / k  # fall behind instead of catching up in a burst
            self._note_rate(loop.time())
            self._flush_outgoing()
            if self._lockstep.on and limit - clock.sim_s <= _GRANT_EPS_S:
                await self._wait_for_grant(limit)
                continue
            # sleep until the next physics step is due (asyncio.sleep(0) still serves the sockets)
            next_s = min(clock.sim_s + dt, limit)
            await asyncio.sleep(max(clock.wall0 + next_s / k - loop.time(), 0.0))

    # -- lockstep ------------------------------------------------------------------------------------
    def enable_lockstep(self, on_blocked: Callable[[float], None]) -> None:
        """From now on sim time waits for grants (the first one: run to 0, i.e. wait)."""
        ls = self._lockstep
        ls.on, ls.granted_s, ls.on_blocked = True, self._clock.sim_s, on_blocked

    def grant(self, until_s: float) -> None:
        """The ground allows sim time up to `until_s` (grants only move forward; a stale one is ignored)."""
        ls = self._lockstep
        if not math.isfinite(until_s):
            self.counters["bad_grant"] += 1
            return
        ls.grants += 1
        if until_s > ls.granted_s:
            ls.granted_s = until_s
            ls.event.set()

    def release_lockstep(self) -> None:
        """Run free again (at the speed-up) without waiting for grants."""
        self._lockstep.on = False
        self._flush_outgoing()
        self._lockstep.event.set()

    @property
    def lockstep(self) -> bool:
        return self._lockstep.on

    async def _wait_for_grant(self, limit: float) -> None:
        ls, clock = self._lockstep, self._clock
        clock.sim_s = max(clock.sim_s, limit)  # within _GRANT_EPS_S: report the grant itself
        if ls.acked_s != limit:
            ls.acked_s = limit
            ls.waits += 1
            if ls.on_blocked is not None:
                ls.on_blocked(limit)
        ls.event.clear()
        loop = asyncio.get_running_loop()
        waited = loop.time()
        udp = [link for link in self.links if isinstance(link, UdpLink) and not link.closed]
        radio = self.radio if self.radio is not None and not self.radio.closed else None
        for link in udp:  # what arrives now is read after the grant, at this same sim time
            loop.remove_reader(link.sock.fileno())
        if radio is not None:
            loop.remove_reader(radio.sock.fileno())
        try:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(ls.event.wait(), _GRANT_POLL_S)
        finally:
            for link in udp:
                if not link.closed:
                    self._on_readable(link)
                    loop.add_reader(link.sock.fileno(), self._on_readable, link)
            if radio is not None and not radio.closed:
                self._on_radio()
                loop.add_reader(radio.sock.fileno(), self._on_radio)
        ls.wait_wall_s += loop.time() - waited

    # -- landing everything (the ground went away) ---------------------------------------------------
    def land_all(self) -> list[str]:
        """Every airborne vehicle to LAND, every armed one on the ground disarmed; what each one did."""
        now = self._clock.sim_s
        done = [f"sysid {ap.sysid}: {failsafes.ground_lost(ap, now)}" for ap in self.autopilots]
        for ap in self.autopilots:
            self._flush(ap)
        return done

    def all_disarmed(self) -> bool:
        return not any(ap.armed for ap in self.autopilots)

    def _note_rate(self, wall: float) -> None:
        clock = self._clock
        if wall - clock.samples[-1][0] < 1.0:
            return
        clock.samples.append((wall, clock.sim_s))
        clock.samples = clock.samples[-10:]
        rtf = self.real_time_factor()
        if rtf is not None and rtf < 0.97 * clock.speedup and wall - clock.lag_log_wall > 5.0:
            clock.lag_log_wall = wall
            if self._lockstep.on:
                log.info("lockstep: the ground paces the sim at real-time factor %.2f of requested %.2f",
                         rtf, clock.speedup)
            else:
                log.warning(
                    "CPU cannot keep up: achieved real-time factor %.2f of requested %.2f", rtf, clock.speedup
                )

    def real_time_factor(self) -> float | None:
        """Sim seconds per wall second over the last ~10 s (None before the first second)."""
        samples = self._clock.samples
        if len(samples) < 2 or samples[-1][0] <= samples[0][0]:
            return None
        return (samples[-1][1] - samples[0][1]) / (samples[-1][0] - samples[0][0])

    @property
    def sim_time_s(self) -> float:
        return self._clock.sim_s

    def stats(self) -> dict[str, Any]:
        """Counters of malformed/ignored input, drops, and the achieved real-time factor."""
        total: Counter[str] = Counter(self.counters)
        for ap in self.autopilots:
            total.update(ap.counters)
        for link in self.links:
            total["truncated"] += link.truncated
            total["send_errors"] += link.send_errors
        if self.radio is not None:
            total["send_errors"] += self.radio.send_errors
            total["bad_radio_frames"] += self.radio.bad_frames
        total["dropped_up"] = sum(p[0].dropped for p in self.paths)
        total["dropped_down"] = sum(p[1].dropped for p in self.paths)
        ls = self._lockstep
        return {
            "event": "stats",
            "sim_time_s": round(self._clock.sim_s, 3),
            "real_time_factor": self.real_time_factor(),
            "counters": dict(sorted(total.items())),
            "lockstep": {"grants": ls.grants, "waits": ls.waits, "wait_wall_s": round(ls.wait_wall_s, 3)},
            "cpu_s": round(time.process_time(), 3),  # this process's CPU time so far
        }

    async def close(self) -> None:
        loop = asyncio.get_running_loop()
        for link in self.links:
            if isinstance(link, UdpLink) and not link.closed:
                loop.remove_reader(link.sock.fileno())
                link.close()
            elif isinstance(link, TcpLink) and link.transport is not None:
                link.transport.close()
        if self.radio is not None and not self.radio.closed:
            loop.remove_reader(self.radio.sock.fileno())
            self.radio.close()
        for server in self._tcp_servers:
            server.close()
            await server.wait_closed()
