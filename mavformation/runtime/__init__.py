"""The flight runtime: planning to run directory (`session.py`), the flight itself (`flight.py`) and its
safety machinery. What other tools build on (sweeps, preflight checks, hardware runs):

- `session.fly_mission(FlyRequest(...), progress, abort=AbortSwitch())` -> `FlyResult` (summary dict,
  run directory). `FlyRequest.sim = SimOptions(speedup, loss, delay_ms, outages, gcs_port, seed,
  lockstep=True)` starts the built-in simulator paced by the flight; `connect=` flies external vehicles.
  summary.json is written on every path; bad input raises `MissionError` before any file exists.
- `simproc.SimProcess.start(mission_path, count, options, period_s=...)`: one simulator process on free
  loopback ports; with `options.lockstep` its `.lockstep` is the pacing channel (`lockstep.Lockstep`:
  `time_s()` the simulator's confirmed clock, `grant(t)`, `wait_reached(t, timeout)`, `manual()` for a
  tick loop, `stats()`), `exited()` completes when it dies. A sweep case = one SimProcess + one flight.
- `flight.run_flight(prepared, endpoints, sysids, options=FlightOptions(...), recorder=..., sink=...,
  lockstep=sim.lockstep, abort=...)` -> `FlightOutcome` (success, reason, safe_state, `verdict`,
  `failsafe`, `formation` δpf numbers). `FlightOptions.silence_abort_wall_s` is the ground-time
  watchdog; `offboard_loss_timeout_s` what to set as PX4 COM_OF_LOSS_T (None: read the vehicle's).
- `abort.AbortSwitch` (`trigger(reason)` stops the bound flight through its abort path) and
  `abort.signal_handlers(switch)` (SIGINT / SIGTERM / SIGHUP into it).
- `failsafe.configure_failsafes(fleet, ...)` -> `FailsafeTiming`: reads / sets the vehicles' lost-link
  failsafe timeouts and fits the stale window under them — the check a preflight command needs.
- `verdict.align(fleet.tracks(), shared_clock=...)` and `verdict.judge(aligned, sysids, world, ...)`:
  separation and clearance from reported positions only, breaches named.
- `pacing.FreePacing` / `pacing.LockstepPacing` and `pacing.stream_setpoints`: tick timing on the
  vehicles' clock and setpoint streams outside the control loop; `safe.MakeSafe`: HOLD / LAND with
  fallbacks, bounded, unreachable vehicles given up.
"""
