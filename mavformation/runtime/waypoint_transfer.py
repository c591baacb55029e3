"""Waypoint plans to and from a fleet: every vehicle's mission, fence and rally points uploaded and
verified by downloading them again, or downloaded as `VehiclePlan`s; all vehicles concurrently.

A plan the vehicle stores differently from what was sent (an item changed, dropped or reordered) is a
WaypointTransferError naming the vehicle and the plan type: an upload counts only once read back.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence
from dataclasses import dataclass

from mavformation.bridge import Fleet
from mavformation.bridge.link import VehicleLink
from mavformation.bridge.waypoint_protocol import WaypointTransferError
from mavformation.waypoints.items import DO_CHANGE_SPEED, PlanType, VehiclePlan, items_match


@dataclass(frozen=True, slots=True)
class UploadReport:
    """One vehicle's upload: item counts per plan type and the ground seconds it took (with the check)."""

    sysid: int
    counts: dict[PlanType, int]
    elapsed_s: float


async def upload_vehicle(link: VehicleLink, plan: VehiclePlan) -> UploadReport:
    """Upload MISSION, FENCE and RALLY, then download each and compare."""
    t0 = time.perf_counter()
    for kind in PlanType:
        await link.upload_plan(kind, plan.items(kind), home=plan.home)
    for kind in PlanType:
        stored = await link.download_plan(kind)
        if not items_match(stored, plan.items(kind)):
            raise WaypointTransferError(f"sysid {plan.sysid}: the {kind.name} plan read back differs from "
                                        f"the one uploaded ({len(stored)} items stored, "
                                        f"{len(plan.items(kind))} sent)")
    return UploadReport(plan.sysid, {kind: len(plan.items(kind)) for kind in PlanType},
                        time.perf_counter() - t0)


async def upload_fleet(fleet: Fleet, plans: Sequence[VehiclePlan]) -> list[UploadReport]:
    """Every plan to the vehicle of its sysid, concurrently."""
    return list(await asyncio.gather(*(upload_vehicle(fleet.link(fleet.index_of(p.sysid)), p)
                                       for p in plans)))


async def download_vehicle(link: VehicleLink, home_fallback: tuple[float, float, float]) -> VehiclePlan:
    """The vehicle's three plans; home from its HOME_POSITION (else `home_fallback`), cruise speed from
    its mission's first DO_CHANGE_SPEED (else 0)."""
    assert link.sysid is not None  # the fleet discovered every vehicle
    sysid = link.sysid
    mission = await link.download_plan(PlanType.MISSION)
    fence = await link.download_plan(PlanType.FENCE)
    rally = await link.download_plan(PlanType.RALLY)
    home = link.telemetry.home
    where = (home.lat_deg, home.lon_deg, home.alt_amsl_m) if home is not None else home_fallback
    cruise = next((item.params[1] for item in mission if item.command == DO_CHANGE_SPEED), 0.0)
    return VehiclePlan(sysid=sysid, home=where, cruise_speed_m_s=cruise, mission=mission, fence=fence,
                       rally=rally)


async def download_fleet(fleet: Fleet, home_fallback: tuple[float, float, float]) -> list[VehiclePlan]:
    return list(await asyncio.gather(*(download_vehicle(fleet.link(i), home_fallback)
                                       for i in range(len(fleet.sysids)))))
