"""mavformation_sim: a multi-vehicle point-mass SITL speaking MAVLink 2 like PX4 (or ArduPilot).

An autopilot stand-in that shares no code with ``mavformation``: everything a ground station learns about
a vehicle it learns over MAVLink. One asyncio process runs N vehicles (sysid 1+i, compid 1) with one
vectorized physics step (``dynamics``), a PX4-like state machine per vehicle (``autopilot``, ``guidance``,
``mission``, ``offboard``, ``params``, ``ftp`` refusing file transfers at once), per-link telemetry
schedules (``telemetry``) of the messages built from sim state (``messages``) framed by ``wire``, UDP/TCP
links with seeded impairment (``link``) and a sim clock with speed-up (``server``). ``ports`` hands free
loopback port blocks to clients that start the sim on non-default ports (``bench``, the tests).

Ports (PX4 SITL scheme, every base configurable; 0 = OS-chosen): vehicle i binds 14580+i and sends to
14540+i (the "offboard"/API link: MAVSDK ``udpin://127.0.0.1:14540+i``); its GCS link binds 18570+i and
sends to 14550; each link answers whoever talked to it last. ArduPilot flavour: also TCP 5760+10i.

CLI: ``mavformation-sim --count N ...`` (or ``python -m mavformation_sim``) prints one JSON line
``{"event": "ready", "flavour", "speedup", "count", "origin", "vehicles": [{"index", "sysid", "compid",
"home", "spawn_ned_m", "offboard": {"bind", "remote"}, "gcs": {...}, "mavsdk_url", "tcp"}]}`` once bound,
and ``{"event": "stats", "sim_time_s", "real_time_factor", "counters"}`` on SIGINT/SIGTERM.
"""
