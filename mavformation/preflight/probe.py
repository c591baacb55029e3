"""What preflight reads from one vehicle: messages, parameters, a TIMESYNC round trip, sequence gaps.

Read-only: nothing is set, armed or streamed. Every request survives a lossy link — REQUEST_MESSAGE is
resent until the message is heard (a streamed copy counts), parameter reads retry with the link's
backoff, TIMESYNC is tried up to `TIMESYNC_TRIES` times — and each has a generous ground-time bound
(`ANSWER_TIMEOUT_S`), because a loaded machine or a radio at 57600 baud answers slowly; a request
that still goes unanswered is a fact ("no answer"), which the checks turn into a no-go.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field

from mavformation.bridge import VehicleLink
from mavformation.bridge.codec import Message
from mavformation.bridge.describe import accuracy_messages
from mavformation.errors import CommandError, LinkError
from mavformation.runtime.failsafe import LOST_LINK_PARAMS
from mavformation.telemetry.linkloss import SequenceGaps
from mavformation.telemetry.rawframes import header

ANSWER_TIMEOUT_S = 20.0  # ground seconds for one message or parameter
TIMESYNC_TRIES = 20

# per flavour, the parameters of the offboard-loss action, the geofence and the speed limit; the lost-link
# timeouts come from the failsafe module, so preflight checks exactly what fly reads
_EXTRA_PARAMS: dict[str, tuple[str, ...]] = {
    "px4": ("COM_OBL_RC_ACT", "GF_ACTION", "MPC_XY_VEL_MAX"),
    "ardupilot": ("GUID_TIMEOUT", "FENCE_ENABLE", "WPNAV_SPEED"),
}
_MESSAGES = ("HEARTBEAT", "AUTOPILOT_VERSION", "GPS_RAW_INT", "SYS_STATUS", "HOME_POSITION")


def params_for(flavour: str) -> tuple[str, ...]:
    return LOST_LINK_PARAMS.get(flavour, ()) + _EXTRA_PARAMS.get(flavour, ())


@dataclass(slots=True)
class LossCounter:
    """A frame tap: frames received and lost (sequence gaps) per vehicle sysid, from the first frame."""

    gaps: SequenceGaps = field(default_factory=SequenceGaps)
    received: dict[int, int] = field(default_factory=dict)
    lost: dict[int, int] = field(default_factory=dict)
    counting: bool = True  # off once preflight is done: the tap stays on the fleet, at no cost

    def tap(self, _timestamp_us: int, direction: str, frame: bytes) -> None:
        head = header(frame) if direction == "in" and self.counting else None
        if head is None:
            return
        gap = self.gaps.gap(head.sysid, head.compid, head.seq)
        self.received[head.sysid] = self.received.get(head.sysid, 0) + 1
        self.lost[head.sysid] = self.lost.get(head.sysid, 0) + (gap or 0)

    def fraction(self, sysid: int) -> tuple[float | None, int]:
        """(lost fraction, frames received); None before any frame."""
        got, lost = self.received.get(sysid, 0), max(self.lost.get(sysid, 0), 0)
        return (lost / (lost + got) if got else None), got


@dataclass(frozen=True, slots=True)
class VehicleFacts:
    """Everything read from one vehicle (None / missing = no answer within the bound)."""

    sysid: int
    flavour: str
    messages: dict[str, Message]
    params: dict[str, float]
    param_errors: dict[str, str]
    rtt_s: float | None


async def _message(link: VehicleLink, name: str) -> tuple[str, Message | None]:
    return name, await link.fetch_message(name, timeout_s=ANSWER_TIMEOUT_S)


async def _param(link: VehicleLink, name: str) -> tuple[str, float | str]:
    try:
        return name, (await link.get_param(name, deadline_s=ANSWER_TIMEOUT_S)).value
    except (CommandError, LinkError) as exc:
        return name, str(exc)


async def probe(link: VehicleLink) -> VehicleFacts:
    """Read every fact of `link`'s (discovered) vehicle, requests in parallel."""
    assert link.sysid is not None and link.flavour is not None  # fleet links are discovered
    flavour = link.flavour.name
    names = dict.fromkeys(_MESSAGES + accuracy_messages(flavour))  # in order, each once
    messages = asyncio.gather(*(_message(link, n) for n in names))
    params = asyncio.gather(*(_param(link, n) for n in params_for(flavour)))
    rtt = link.timesync_rtt(tries=TIMESYNC_TRIES, timeout_s=ANSWER_TIMEOUT_S)
    got_messages, got_params, rtt_s = await asyncio.gather(messages, params, rtt)
    values = {n: v for n, v in got_params if isinstance(v, float)}
    errors = {n: v for n, v in got_params if isinstance(v, str)}
    return VehicleFacts(sysid=link.sysid, flavour=flavour,
                        messages={n: m for n, m in got_messages if m is not None},
                        params=values, param_errors=errors, rtt_s=rtt_s)
