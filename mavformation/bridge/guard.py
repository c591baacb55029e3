"""What a vehicle link refuses to believe without a key: other addresses, impossible positions, lone
contradicting HEARTBEATs.

- Address binding: a link is bound to the address that answered discovery. A datagram from any other
  address carrying the vehicle's sysid is dropped and counted; it never re-points the link, so the
  ground's setpoints keep going to the real vehicle.
- Plausibility: a LOCAL_POSITION_NED further from the last believed one than the vehicle could fly
  since then (`speed_m_s` × Δt of its own stamps + `margin_m`) is not believed. The last believed sample
  stays the reference, so the real track passes again at once, while a vehicle whose reports keep
  failing goes stale and the flight's stale-vehicle policy holds the formation.
- HEARTBEAT confirmation: `HeartbeatConfirmation.repeated` says whether the latest HEARTBEAT agrees with
  the one before it; the flight aborts on a lost mode or a disarm only once it is repeated, so one
  forged "disarmed" cannot end a flight (commands still see every HEARTBEAT at once).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

from mavformation.bridge.codec import CodecStats, Message
from mavformation.bridge.transport import Address

logger = logging.getLogger(__name__)

Triple = tuple[float, float, float]


@dataclass(slots=True)
class LinkGuard:
    """Per-link binding, plausibility gate and counters of what was refused."""

    speed_m_s: float = 25.0  # above any multicopter's MPC_XY_VEL_MAX / WPNAV_SPEED (12-20 m/s)
    margin_m: float = 2.0  # GPS/EKF noise and resets between two samples
    bound: Address | None = None
    wrong_address: int = 0
    implausible: int = 0

    def from_bound(self, source: Address | None, messages: Sequence[Message], sysid: int | None) -> bool:
        """False (and counted) for a datagram from another address than the bound one."""
        if self.bound is None or source is None or source == self.bound:
            return True
        claimed = sum(1 for msg in messages if msg.get_srcSystem() == sysid)
        if claimed and not self.wrong_address:
            logger.warning("sysid %s: frames from %s:%d, not the vehicle's %s:%d, are dropped", sysid,
                           *source, *self.bound)
        self.wrong_address += claimed
        return False

    def bind(self, source: Address | None) -> bool:
        """Bind to `source` if not bound yet; True when this call bound it."""
        if self.bound is not None or source is None:
            return False
        self.bound = source
        return True

    def plausible(self, msg: Message, last_ms: int | None, last_position: Triple) -> bool:
        """Whether the position of `msg` is reachable from the last believed sample (counted if not)."""
        x, y, z = float(msg.x), float(msg.y), float(msg.z)
        finite = math.isfinite(x) and math.isfinite(y) and math.isfinite(z)
        if finite and (last_ms is None or not math.isfinite(last_position[0])):
            return True
        if finite:
            assert last_ms is not None
            dt = abs(int(msg.time_boot_ms) - last_ms) / 1000.0
            jump = math.dist((x, y, z), last_position)
            if jump <= self.speed_m_s * dt + self.margin_m:
                return True
        self.implausible += 1
        return False


@dataclass(slots=True)
class HeartbeatConfirmation:
    """Whether the latest HEARTBEAT's (armed, base_mode, custom_mode) repeats the one before it."""

    latest: tuple[int, int] | None = None
    repeated: bool = False

    def observe(self, base_mode: int, custom_mode: int) -> None:
        state = (base_mode, custom_mode)
        self.repeated = state == self.latest
        self.latest = state


def signing_hint(stats: CodecStats) -> str:
    """Why a link with a key may hear nothing: the vehicle does not sign, or signs with another key."""
    if stats.unsigned:
        return (f" ({stats.unsigned} unsigned frames dropped: the vehicles do not sign; provision them "
                "with `mavformation keys push`)")
    if stats.bad_signature:
        return f" ({stats.bad_signature} frames with a bad signature dropped: a different key?)"
    return ""
