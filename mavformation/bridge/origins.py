"""Where each vehicle's LOCAL_NED frame lies in the mission frame: its EKF origin, learnt over MAVLink.

Every PX4 or ArduPilot vehicle reports LOCAL_POSITION_NED from its own EKF origin (set where it first had
a GPS fix), so the local positions of two vehicles are in two frames. The mission frame is the tangent
plane at the mission's geodetic anchor (`frames.geodetic_to_ned`). A vehicle's frame is one translation
away from it; this module finds that translation from, in order of preference:

1. GPS_GLOBAL_ORIGIN — the EKF origin itself;
2. HOME_POSITION — the home's geodetic position and its LOCAL_NED position, together;
3. GLOBAL_POSITION_INT paired with a LOCAL_POSITION_NED of the same instant (the vehicle nearly still).

`learn_frames` requests the first two from every vehicle and waits for an answer; a vehicle for which
none of the three is known is an error naming it — flying it would put it wherever its frame happens to
be. The offsets are handed to `Fleet.use_frames`, which then reports mission-frame positions and maps
setpoints back into each vehicle's own frame.
"""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from mavformation.bridge.telemetry import VehicleTelemetry
from mavformation.errors import CommandError, LinkError
from mavformation.frames import geodetic_to_ned

if TYPE_CHECKING:
    from mavformation.bridge.fleet import Fleet

FloatArray = NDArray[np.float64]
Anchor = tuple[float, float, float]

MSG_GPS_GLOBAL_ORIGIN = 49
MSG_HOME_POSITION = 242
# GLOBAL_POSITION_INT and LOCAL_POSITION_NED count as one instant within this much vehicle time, and only
# while the vehicle moves slower than this (so the pairing error stays below ~1 cm)
_PAIR_WINDOW_S = 0.02
_PAIR_MAX_SPEED_M_S = 0.5


@dataclass(frozen=True, slots=True)
class VehicleFrame:
    """One vehicle's LOCAL_NED zero in the mission frame (NED metres) and the message it came from."""

    origin_ned_m: FloatArray
    source: str


def frame_of(tel: VehicleTelemetry, anchor: Anchor) -> VehicleFrame | None:
    """The vehicle's frame from what its telemetry holds so far (None: not known yet)."""
    if tel.ekf_origin is not None:
        return VehicleFrame(geodetic_to_ned(*tel.ekf_origin, anchor), "GPS_GLOBAL_ORIGIN")
    if tel.home is not None:
        home = tel.home
        at = geodetic_to_ned(home.lat_deg, home.lon_deg, home.alt_amsl_m, anchor)
        return VehicleFrame(at - home.position_ned_m, "HOME_POSITION")
    glob = tel.global_position
    local = np.array(tel.position_ned_m)
    if glob is None or tel.local_time_ms is None or not np.isfinite(local).all():
        return None
    same_instant = abs(glob.time_boot_ms - tel.local_time_ms) / 1000.0 <= _PAIR_WINDOW_S
    if not same_instant or float(np.linalg.norm(glob.velocity_ned_m_s)) > _PAIR_MAX_SPEED_M_S:
        return None
    at = geodetic_to_ned(glob.lat_deg, glob.lon_deg, glob.alt_amsl_m, anchor)
    return VehicleFrame(at - local, "GLOBAL_POSITION_INT")


async def learn_frames(fleet: Fleet, anchor: Anchor, timeout_s: float) -> list[VehicleFrame]:
    """Every vehicle's frame, in formation order; LinkError naming each vehicle whose origin is unknown
    after `timeout_s` ground seconds (the requests are retried once a second meanwhile)."""
    links = [fleet.link(i) for i in range(len(fleet))]

    async def ask(index: int) -> VehicleFrame | None:
        link = links[index]
        tel = link.telemetry
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        rounds = 0
        # the first round waits for GPS_GLOBAL_ORIGIN itself; later ones take whichever source is known
        while (tel.ekf_origin is None and rounds == 0) or frame_of(tel, anchor) is None:
            if loop.time() >= end:
                return None
            for message_id in (MSG_GPS_GLOBAL_ORIGIN, MSG_HOME_POSITION):
                # a refusal is an answer too: the other sources may still tell
                with contextlib.suppress(CommandError):
                    await link.request_message(message_id)
            await link.wait_for(lambda: tel.ekf_origin is not None, min(1.0, max(end - loop.time(), 0.0)))
            rounds += 1
        return frame_of(tel, anchor)

    frames = await asyncio.gather(*(ask(i) for i in range(len(links))))
    unknown = [f"#{i} sysid {fleet.sysids[i]}" for i, frame in enumerate(frames) if frame is None]
    if unknown:
        raise LinkError(f"origin unknown for {', '.join(unknown)}: no GPS_GLOBAL_ORIGIN, HOME_POSITION or "
                        f"GLOBAL_POSITION_INT with a matching LOCAL_POSITION_NED within {timeout_s:g} s; "
                        f"not flying a vehicle whose frame is unknown")
    return [frame for frame in frames if frame is not None]
