"""The bridge: the only ground-side code speaking MAVLink (docs/architecture.md §1). Setpoints out, states in.

API guide (for the flight runtime)
==================================

Open, discover, wait::

    from mavformation.bridge import Fleet, LinkOptions
    fleet = await Fleet.open("udpin://0.0.0.0:{14540+i}", expected_sysids=[1, 2, 3],
                             flavour="auto",                # or "px4" / "ardupilot"
                             message_rates_hz={32: 50.0},   # LOCAL_POSITION_NED at 50 Hz (optional)
                             tap=tlog_writer.tap)           # callable(timestamp_us, "in"|"out", frame)
    await fleet.wait_healthy(timeout_s=10)                  # LinkError names who is not and why
    try: ... finally: await fleet.close()                   # or `async with fleet:`

Endpoints: a template, a list, or ONE UDP endpoint for all vehicles (e.g. PX4's GCS port
`udpin://0.0.0.0:14550`), demultiplexed by sysid. Schemes: udpin (listen, answer the sender), udpout
(send first), tcpout (ArduPilot SITL 5760+10i; reconnects if the peer restarts).
Formation index i is the position of a sysid in `expected_sysids` (endpoint order does not matter).
`fleet.sysids[i]`, `fleet.index_of(sysid)`, `fleet.link(i)` -> `VehicleLink`.

Every-tick calls (synchronous, never await, safe inside the control step):

- `fleet.snapshot() -> dict[index, VehicleState]` (LOCAL_NED; `time_s` = vehicle time_boot of the
  latest LOCAL_POSITION_NED; `link_ok` False once HEARTBEAT is older than `LinkOptions.stale_timeout_s`
  (3 vehicle seconds, floored at 0.3 wall s); `age_s` = ground seconds since that position arrived).
- `fleet.send_setpoints([Setpoint(sysid, position_ned_m, velocity_ned_m_s, acceleration_ned_m_s2,
  yaw_rad)])` -> one SET_POSITION_TARGET_LOCAL_NED per vehicle, target ids set, type_mask from the
  groups given (pos+vel+acc, no yaw = 0x0C00). Convert from the planar core frame with
  `mavformation.frames.enu_to_ned`. `fleet.send_targets(pos, vel, acc)` does the same from (N, 3)
  arrays in formation order without `Setpoint` objects (the control loop's fast path).
- `fleet.vehicle_time_s()` -> the vehicles' clock (seconds, monotonic, follows a sim at speed-up K);
  `fleet.vehicle_clock_rate()` -> K; `await fleet.sleep_vehicle_s(dt)` sleeps vehicle seconds (LinkError
  if every vehicle's clock stops). The clock never runs more than 3 sample intervals past the newest stamp.
  `fleet.use_clock(source)` replaces it by a better one all vehicles share (a lockstep simulator's
  confirmed time): links then judge staleness on it too.
- `fleet.unhealthy() -> [index]`; `fleet.last_heard_s()` (ground time of the latest message from any
  vehicle: the flight's silence watchdog); `fleet.record_tracks()` then `fleet.tracks()` -> per vehicle
  every LOCAL_POSITION_NED received (vehicle s, ground s, N, E, D): what a safety verdict may use.

Flight phases (awaitable; each runs on all vehicles concurrently, or on `indices=[...]`, and raises
one `FleetCommandError` with `.failures {index: exception}` and `.succeeded` after all were tried):

- `await fleet.takeoff(altitude_m, timeout_s=60)`: PX4 = PARAM_SET MIS_TAKEOFF_ALT, arm, NAV_TAKEOFF
  (NaN params), ends in HOLD; ArduPilot = GUIDED, arm, NAV_TAKEOFF p7 relative. Waits for the altitude.
- `await fleet.enter_offboard(lambda: hold_setpoints, prime_s=1.0, rate_hz=20)`: streams first (vehicle
  time), then OFFBOARD / GUIDED confirmed by HEARTBEAT. Your loop must stream right after it returns.
- `await fleet.set_mode(FlightMode.X)`, `fleet.hold()`, `fleet.land(wait=False)`, `fleet.arm()`,
  `fleet.disarm()`. Mode changes are confirmed by HEARTBEAT (DO_SET_MODE ACCEPTED is not enough).
  `set_mode` / `hold` / `land` take `deadline_s` (ground seconds per vehicle) and `silent_s` (a vehicle
  not heard from that long is given up as unreachable instead of waited for).

Every command and parameter exchange is resent with backoff (`command_timeout_s` = 0.5 vehicle s, then
x`command_backoff` 1.5, at most `command_max_interval_s` 2 s) until its effect is observed or
`command_deadline_s` (10 ground s) passed; a lost ACK with the state changed is success, a refused retry
after the change is success (`operations.py`).

Single-vehicle level (`VehicleLink`): `command_long(cmd, 7 params)` confirmed by its ACK (with
IN_PROGRESS handling), `command_confirmed(cmd, params, predicate)` confirmed by the observed state;
`set_mode`, `arm`, `takeoff`, `land`, `hold`, `get_param`, `set_param`,
`set_message_interval`, `request_message`, `send_setpoint`, `state()`, `healthy`, `link_ok`, `mode`,
`armed`, `telemetry.global_position` / `telemetry.home`, `statustexts`, `codec.stats`,
`await link.wait_for(predicate, timeout_s) -> bool` (re-checked on every message and every 0.1 s).
Costs per message: `mavformation bench bridge`.

Errors: `CommandFailedError(CommandError)` names the command, the sysid and the MAV_RESULT (None =
no ACK); `.temporarily_rejected` is PX4's "not now". Discovery and health problems are `LinkError`.

Codec (sans-I/O, for telemetry and tests): `Codec().parse(bytes)` (a stream),
`Codec().parse_datagram(frame)` (one datagram or tlog frame; high-rate telemetry comes back as a
`FastMessage` with the same accessors), `decode_frames(bytes)`. Record a tlog with
`Fleet.open(..., tap=TlogWriter(path).tap)`; mavformation/telemetry/tlog.py owns the format.
"""

import os

os.environ.setdefault("MAVLINK20", "1")  # before any pymavlink import: mavutil users get MAVLink 2 too

from mavformation.bridge.codec import Codec, CodecStats, decode_frames
from mavformation.bridge.endpoints import Endpoint, expand_endpoints
from mavformation.bridge.errors import CommandFailedError
from mavformation.bridge.flavour import Flavour
from mavformation.bridge.flavour_registry import select_flavour
from mavformation.bridge.fleet import Fleet, FleetCommandError
from mavformation.bridge.link import Direction, Tap, VehicleLink
from mavformation.bridge.link_types import LinkOptions
from mavformation.bridge.operations import ParamValue

__all__ = [
    "Codec",
    "CodecStats",
    "CommandFailedError",
    "Direction",
    "Endpoint",
    "Flavour",
    "Fleet",
    "FleetCommandError",
    "LinkOptions",
    "ParamValue",
    "Tap",
    "VehicleLink",
    "decode_frames",
    "expand_endpoints",
    "select_flavour",
]
