"""The mission-mode separation guard's decisions (runtime/mission_guard.py), on two planned tracks that
cross: the plan keeps the pair apart only if both keep to their schedules. In process, no sockets."""

from __future__ import annotations

import numpy as np
import pytest

from mavformation.runtime.mission_guard import PAUSE_GIVE_UP_S, MissionGuard, Tracks

D_SEP = 1.5
SPEED = 1.5
DT = 0.05


def crossing() -> Tracks:
    """Vehicle 0 flies east along y = 0 through the origin at t = 10 s; vehicle 1 flies north along
    x = 0 and passes the origin at t = 13 s, when vehicle 0 is 4.5 m past it."""
    t = np.arange(0.0, 30.0 + 1e-9, 0.1)
    east = np.stack([SPEED * (t - 10.0), np.zeros_like(t)], axis=1)
    north = np.stack([np.zeros_like(t), SPEED * (t - 13.0)], axis=1)
    return Tracks(t, np.stack([east, north], axis=1))


def guard() -> MissionGuard:
    return MissionGuard(crossing(), D_SEP, 0.1, (1, 2))


def fly(g: MissionGuard, lag_s: tuple[float, float], until_s: float, start_s: float = 5.0
        ) -> list[tuple[float, tuple[int, ...], tuple[int, ...]]]:
    """Each vehicle on its own track `lag_s` behind the clock, stopped while the guard has it paused
    (an ideal stop: it keeps its schedule time); returns (t, paused, continued) of every decision."""
    tau = np.array([start_s - lag_s[0], start_s - lag_s[1]])
    g.tau_s = tau.copy()
    decisions = []
    t = start_s
    while t < until_s:
        moving = np.array([i not in g.waiting_for for i in range(2)])
        tau = tau + DT * moving
        xy = g.tracks.at(tau)
        vel = np.array([[SPEED, 0.0], [0.0, SPEED]]) * moving[:, None]
        d = g.decide(xy, vel, now_s=t, dt_s=DT, finished=np.zeros(2, dtype=bool))
        if d.pause or d.resume:
            decisions.append((round(t, 2), d.pause, d.resume))
        t += DT
    return decisions


def test_a_fleet_on_schedule_is_never_paused() -> None:
    g = guard()
    assert fly(g, (0.0, 0.0), 25.0) == []
    assert g.pauses == 0 and g.min_predicted_m > D_SEP
    assert g.tau_s == pytest.approx([25.0, 25.0], abs=0.1)  # the projection follows both schedules


def test_the_vehicle_ahead_is_paused_until_the_crossing_is_clear() -> None:
    g = guard()
    decisions = fly(g, (2.5, 0.0), 25.0)  # vehicle 0 is 2.5 s late: on schedule they would meet
    pauses = [d for d in decisions if d[1]]
    assert pauses and all(d[1] == (1,) for d in pauses)  # always the one ahead: sysid 2
    assert decisions[-1][2] == (1,) and 1 not in g.waiting_for  # and it was let go again
    assert g.log[0]["action"] == "pause" and g.log[0]["sysid"] == 2 and g.log[0]["waits_for"] == 1
    assert float(g.log[0]["lead_s"]) == pytest.approx(2.5, abs=0.1)  # type: ignore[arg-type]
    assert g.paused_s[1] > 0.0 and g.paused_s[0] == 0.0
    summary = g.as_dict()
    assert summary["pauses"] == g.pauses and summary["events"] == g.log
    assert all("mission guard: " in g.describe(e) for e in g.log)


def test_the_pause_keeps_the_pair_apart() -> None:
    g = guard()
    tau = np.array([5.0 - 2.5, 5.0])
    g.tau_s = tau.copy()
    closest = np.inf
    t = 5.0
    while t < 25.0:
        moving = np.array([i not in g.waiting_for for i in range(2)])
        tau = tau + DT * moving
        xy = g.tracks.at(tau)
        closest = min(closest, float(np.hypot(*(xy[0] - xy[1]))))
        g.decide(xy, np.array([[SPEED, 0.0], [0.0, SPEED]]) * moving[:, None], now_s=t, dt_s=DT,
                 finished=np.zeros(2, dtype=bool))
        t += DT
    assert closest >= D_SEP
    unguarded = crossing().at(np.array([13.0 - 2.5, 13.0]))  # the same lag, nobody paused
    assert np.hypot(*(unguarded[0] - unguarded[1])) < D_SEP


def test_a_pause_that_cannot_end_gives_up() -> None:
    g = guard()
    g.tau_s = np.array([7.5, 10.0])
    xy = g.tracks.at(g.tau_s)
    still = np.zeros((2, 2))
    d = g.decide(xy, still, now_s=0.0, dt_s=DT, finished=np.zeros(2, dtype=bool))
    assert d.pause == (1,)
    assert g.stuck(PAUSE_GIVE_UP_S - 1.0) is None
    # vehicle 0 never moves on: the pause would last for ever
    g.decide(xy, still, now_s=PAUSE_GIVE_UP_S, dt_s=DT, finished=np.zeros(2, dtype=bool))
    reason = g.stuck(PAUSE_GIVE_UP_S)
    assert reason is not None and "sysid 2 paused" in reason and "sysid 1" in reason
