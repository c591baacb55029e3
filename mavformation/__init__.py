"""mavformation: plan, deform and fly a UAV formation through clutter over MAVLink.

The pure core (geometry, world, planning, formation) is importable without any I/O library;
the bridge, telemetry and runtime layers compose it into flights (see docs/architecture.md §1).
"""

__version__ = "0.1.0"
