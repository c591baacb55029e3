"""Running preflight: on an open fleet (what `fly` does before take-off) or on its own connection (what
`mavformation preflight` does), every vehicle probed in parallel.

Nothing is set, armed or streamed; the fleet's GCS heartbeat and the link's telemetry requests are all
that goes out besides the read requests. A fleet that cannot be opened (a vehicle silent, a sysid
missing, unexpected or seen twice) is a no-go report naming every expected vehicle and the problem,
not an exception.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Sequence
from dataclasses import dataclass

from mavformation.bridge import Fleet, LinkOptions
from mavformation.errors import LinkError
from mavformation.mission import Mission
from mavformation.preflight.checks import Expectations, not_found, start_slots_xy, vehicle_checks
from mavformation.preflight.probe import ANSWER_TIMEOUT_S, LossCounter, probe
from mavformation.preflight.report import PreflightReport, VehicleReport
from mavformation.runtime.flight import STALE_ABORT_S

HOME_TOLERANCE_M = 2.0  # a consumer GPS is good to ~1-2 m; more than that is another slot or a bad home
DISCOVERY_TIMEOUT_S = 20.0
HEALTHY_TIMEOUT_S = 20.0
LOSS_SAMPLE_FRAMES = 100  # ~140 frames sent: a loss estimate good to ±4 % at 30 %, 5 sigma under MAX_LOSS


@dataclass(frozen=True, slots=True)
class PreflightSettings:
    """`offboard_loss_timeout_s`: the PX4 COM_OF_LOSS_T fly will set (None: the vehicle's own is used)."""

    home_tolerance_m: float = HOME_TOLERANCE_M
    offboard_loss_timeout_s: float | None = None
    stale_abort_s: float = STALE_ABORT_S

    def __post_init__(self) -> None:
        if not self.home_tolerance_m > 0:
            raise ValueError(f"home tolerance must be > 0 m (got {self.home_tolerance_m!r})")


def expectations(mission: Mission, sysids: Sequence[int], flavours: Sequence[str],
                 settings: PreflightSettings) -> Expectations:
    """What `mission` needs of the vehicles `sysids` (formation order) of the given flavours."""
    if len(sysids) != mission.formation.count or len(flavours) != len(sysids):
        raise ValueError(f"{len(sysids)} sysids / {len(flavours)} flavours for a formation of "
                         f"{mission.formation.count}")
    return Expectations(sysids=tuple(sysids), slots_xy_m=start_slots_xy(mission),
                        anchor=mission.vehicles.home, flavours=tuple(flavours),
                        cruise_speed_m_s=mission.motion.cruise_speed_m_s,
                        home_tolerance_m=settings.home_tolerance_m, stale_abort_s=settings.stale_abort_s,
                        offboard_loss_timeout_s=settings.offboard_loss_timeout_s,
                        separation_budget_m=mission.formation.separation_margin_m)


async def check_fleet(fleet: Fleet, expect: Expectations, loss: LossCounter | None = None) -> PreflightReport:
    """Probe every vehicle of `fleet` and judge it. `loss`: a counter tapped on the fleet since it opened
    (default: one tapped from now on, so the loss is measured over the probe's own traffic)."""
    wall0 = time.monotonic()
    if loss is None:
        loss = LossCounter()
        fleet.add_tap(loss.tap)
    facts = await asyncio.gather(*(probe(fleet.link(i)) for i in range(len(fleet))))
    await _enough_frames(fleet, loss)
    loss.counting = False
    vehicles = []
    for i, fact in enumerate(facts):
        link = fleet.link(i)
        checks = vehicle_checks(fact, expect, loss=loss.fraction(fact.sysid), armed=link.armed,
                                mode=link.mode,
                                signed=(link.options.signing is not None, link.codec.stats.signed_in))
        vehicles.append(VehicleReport(fact.sysid, tuple(checks)))
    return PreflightReport(tuple(vehicles), wall_s=time.monotonic() - wall0)


async def _enough_frames(fleet: Fleet, loss: LossCounter) -> None:
    """Wait (bounded) until every vehicle sent LOSS_SAMPLE_FRAMES frames, so its loss is an estimate."""
    deadline = time.monotonic() + ANSWER_TIMEOUT_S
    while time.monotonic() < deadline and any(loss.fraction(s)[1] < LOSS_SAMPLE_FRAMES for s in fleet.sysids):
        await asyncio.sleep(0.05)


async def preflight(endpoints: str | Sequence[str], expect: Expectations, *, flavour: str = "auto",
                    discovery_timeout_s: float = DISCOVERY_TIMEOUT_S,
                    options: LinkOptions | None = None) -> PreflightReport:
    """Open the fleet at `endpoints` (with `options`: e.g. a signing key), check it, close it."""
    wall0 = time.monotonic()
    loss = LossCounter()
    try:
        fleet = await Fleet.open(endpoints, expect.sysids, flavour=flavour, tap=loss.tap, options=options,
                                 discovery_timeout_s=discovery_timeout_s)
    except LinkError as exc:
        return PreflightReport(tuple(VehicleReport(s, tuple(not_found(s, str(exc)))) for s in expect.sysids),
                               wall_s=time.monotonic() - wall0)
    try:
        with contextlib.suppress(LinkError):  # judged per vehicle below: a silent one fails its checks
            await fleet.wait_healthy(HEALTHY_TIMEOUT_S)
        report = await check_fleet(fleet, expect, loss)
    finally:
        await fleet.close()
    return PreflightReport(report.vehicles, wall_s=time.monotonic() - wall0)
