"""A mission file's waypoint plans: the same plan and maneuver `fly` would fly (`prepare_flight`, with
its re-plans and seed), exported per vehicle (`waypoints.export`), plus what our `.plan` files add."""

from __future__ import annotations

import time

import numpy as np

from mavformation.errors import FormationError
from mavformation.mission import Mission
from mavformation.runtime.prepare import prepare_flight
from mavformation.waypoints.export import ExportSettings, home_of, vehicle_plans
from mavformation.waypoints.fence import to_geodetic
from mavformation.waypoints.items import VehiclePlan
from mavformation.waypoints.qgc_plan import PlanExtras


def mission_plans(mission: Mission, settings: ExportSettings | None = None) -> tuple[VehiclePlan, ...]:
    """Every vehicle's plan; FormationError when the planner found nothing that reaches the goal."""
    prepared = prepare_flight(mission, time.perf_counter)
    if prepared.failure is not None or prepared.maneuver is None:
        raise FormationError(f"{mission.name}: nothing to export ({prepared.failure or 'no maneuver'})")
    return vehicle_plans(mission, prepared.maneuver, settings)


def plan_extras(mission: Mission) -> PlanExtras:
    """Fence margin (vehicle radius) and the formation's start and goal, for the `.plan` files."""
    ends = to_geodetic(np.array([mission.start_xy_m, mission.goal_xy_m]), home_of(mission))
    return PlanExtras(mission.formation.vehicle_radius_m, (float(ends[0, 0]), float(ends[0, 1])),
                      (float(ends[1, 0]), float(ends[1, 1])))
