"""Which flavour a link uses: the user's choice, or the one HEARTBEAT.autopilot names.

The registry sits above the strategies (`px4.py`, `ardupilot.py`) and the seam they implement
(`flavour.py`), so the imports run one way: registry -> strategies -> seam.
"""

from __future__ import annotations

import logging

from mavformation.bridge.ardupilot import ArduPilotFlavour
from mavformation.bridge.flavour import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4, Flavour
from mavformation.bridge.px4 import PX4Flavour

logger = logging.getLogger(__name__)


def select_flavour(requested: str | Flavour, heartbeat_autopilot: int | None) -> Flavour:
    """The strategy for a link: `requested` = "auto" | "px4" | "ardupilot" | a Flavour instance.

    "auto" uses HEARTBEAT.autopilot: 12 -> PX4, 3 -> ArduPilot; anything else (GENERIC from a MAVSDK
    server emulation, for instance) falls back to PX4's encoding, which those emulators use.
    """
    if not isinstance(requested, str):
        return requested
    key = requested.strip().lower()
    if key == "px4":
        return PX4Flavour()
    if key == "ardupilot":
        return ArduPilotFlavour()
    if key != "auto":
        raise ValueError(f"flavour: expected 'auto', 'px4' or 'ardupilot', got {requested!r}")
    if heartbeat_autopilot is None:
        raise ValueError("flavour 'auto' needs a HEARTBEAT first")
    if heartbeat_autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ArduPilotFlavour()
    if heartbeat_autopilot != MAV_AUTOPILOT_PX4:
        logger.warning("HEARTBEAT autopilot=%d is neither PX4 nor ArduPilot; using PX4 encoding",
                       heartbeat_autopilot)
    return PX4Flavour()
