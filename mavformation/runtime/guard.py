"""The run-time separation guard: slow or hold the progress while a pair is predicted to come too close.

The plan certifies the *targets'* separation; the vehicles lag their targets (a slow vehicle, a limit, a
gust, a lossy link), and nothing in the control law keeps two lagging vehicles apart. Each tick the guard
predicts every vehicle over the next `horizon_s`: its position now, plus its target's planned motion over
the horizon (at the current progress rate), plus its velocity error (own velocity minus the target's)
carried on for up to `VELOCITY_ERROR_S` — so a fleet flying exactly as planned is predicted exactly on
the plan, and only tracking errors that close a pair make the guard act. When the smallest predicted pair
distance is below d_sep + margin the progress rate r is wound down, when it is back above the band plus a
hysteresis r is wound up again; at bounded rates (`SLOW_PER_S`, `BRAKE_PER_S` below d_sep,
`RESUME_PER_S`) whose effect on the references' acceleration, v ṙ, is fed forward (a step in r would be a
step in speed). r = 0 holds the formation on its current targets; the vehicles converge to them (the
plan's own separation), the prediction recovers and the progress resumes.

Each change between free, slowed and held is an event (the flight's events: summary and Rerun
recording); `as_dict` sums them up for the summary.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

HORIZON_S = 3.5  # prediction horizon: longer than the slowing below needs to stop the progress
# progress rate change per second (the references' speed changes by v ṙ: at v_ref 1.5 m/s, 0.9 m/s² when
# slowing, 1.5 m/s² when a breach is predicted, 0.3 m/s² when resuming: resume gently, brake firmly)
SLOW_PER_S = 0.6
BRAKE_PER_S = 1.0
RESUME_PER_S = 0.2
# a velocity error is carried this long: PX4's velocity integrator (MPC_XY_VEL_I_ACC) gives its cascade a
# slow mode of ~4 s (docs/algorithms.md, "Separation guard"); a first-order 0.2 s lag would correct in ~1 s
VELOCITY_ERROR_S = 2.0
# a pair's relative tracking error counts this many times against its planned distance: what the vehicles
# lag by, their integrators overshoot by when the plan stops or turns (the error may flip sign)
OVERSHOOT = 2.0
MAX_MARGIN_M = 0.3
PREDICT_MIN_RATE = 0.3  # the horizon's planned motion at no less than this rate, so resuming is foreseen
_SAMPLES = 15  # horizon samples
# a hold that has not recovered after this long will not: the plan itself leaves the pair no room (seen on
# a random map certified with 0.1 m of slack); the flight aborts and holds instead of waiting for the
# loop's timeout
HOLD_GIVE_UP_S = 20.0
_SLOWED_BELOW = 0.999  # rates above this count as free


def guard_margin_m(separation_m: float, planned_min_separation_m: float) -> float:
    """The band above d_sep: at most MAX_MARGIN_M, and at most half the plan's own slack, so a formation
    flying exactly as planned is never slowed."""
    slack = max(planned_min_separation_m - separation_m, 0.0)
    return max(min(MAX_MARGIN_M, slack / 2.0), 0.02)


def horizon_s(count: int = _SAMPLES, horizon: float = HORIZON_S) -> FloatArray:
    """The guard's prediction times (s), from 0 to the horizon."""
    return np.linspace(0.0, horizon, count)


def predicted_min_distance(xy: FloatArray, vel: FloatArray, planned: FloatArray, times_s: FloatArray,
                           flown_share: float = 1.0, *, overshoot: float = 0.0,
                           accuracy_m: FloatArray | None = None) -> tuple[float, int, int]:
    """(smallest predicted pair distance, i, j) over the horizon. `planned` (K, N, 2): the targets at the
    K horizon times (planned[0] now); prediction p_i + (p*_i(h) - p*_i(0)) + (v_i - v*_i) h.

    v*_i is the velocity the targets move at *now*: `flown_share` of the horizon's planned velocity (the
    current progress rate over the rate the horizon was taken at). Measured against the horizon's rate
    instead, a fleet held at rest on its targets has a velocity error of minus the planned velocity, which
    carried on bends the prediction off the plan wherever the plan rotates: a held formation at a turn was
    predicted 0.1 m closer than its own targets and never resumed (random_dense map 3).

    `accuracy_m` (N,): an allowance per vehicle (the guard passes the stated horizontal accuracy times
    1 - rate). A pair predicted closer than planned by no more than a_i + a_j is within what the two
    positions are known to: noise that progress control cannot remove, and that preflight's accuracy
    check fits into the plan's margin above d_sep. Only the shortfall beyond it counts; 7 PX4 SIH
    vehicles (0.29 m each) were otherwise held until the guard gave up, the pairs' errors never shrinking
    while the formation stood still."""
    ref_vel = (planned[1] - planned[0]) / times_s[1] * flown_share
    carried = np.minimum(times_s, VELOCITY_ERROR_S)[:, None, None]
    future = xy[None] + (planned - planned[0][None]) + (vel - ref_vel)[None] * carried
    i, j = np.triu_indices(xy.shape[0], k=1)
    gaps = np.hypot(*(future[:, j] - future[:, i]).transpose(2, 0, 1))  # (K, pairs)
    planned_gaps = np.hypot(*(planned[:, j] - planned[:, i]).transpose(2, 0, 1))
    allowance = np.zeros(i.size) if accuracy_m is None else accuracy_m[i] + accuracy_m[j]
    gaps = np.where(gaps < planned_gaps, np.minimum(planned_gaps, gaps + allowance[None]), gaps)
    if overshoot > 0.0:  # nor closer than the plan less `overshoot` times the pair's relative error now
        error = xy - planned[0]
        relative = np.maximum(np.hypot(*(error[j] - error[i]).T) - allowance, 0.0)
        gaps = np.minimum(gaps, planned_gaps - overshoot * relative[None])
    k = int(np.argmin(np.min(gaps, axis=0)))
    return float(np.min(gaps[:, k])), int(i[k]), int(j[k])


@dataclass(slots=True)
class SeparationGuard:
    """Stateful between ticks only for its events; `rate(...)` is the decision."""

    separation_m: float
    margin_m: float
    sysids: tuple[int, ...]
    event: Callable[..., None]
    accuracy_m: FloatArray | None = None  # (N,) each vehicle's stated position accuracy
    current: float = 1.0
    state: str = "free"
    interventions: int = 0
    holds: int = 0
    slowed_s: float = 0.0
    min_rate: float = 1.0
    min_predicted_m: float = math.inf
    held_since_s: float | None = None  # vehicle time the current hold began
    _log: list[dict[str, object]] = field(default_factory=list)

    @property
    def predict_rate(self) -> float:
        """The progress rate the horizon's planned motion is taken at."""
        return max(self.current, PREDICT_MIN_RATE)

    def hold(self) -> None:
        """The runtime held the formation (a stale vehicle): the progress resumes from rest, ramping up."""
        self.current = 0.0

    def rate(self, xy: FloatArray, vel: FloatArray, planned: FloatArray, times_s: FloatArray, *,
             now_s: float, dt_s: float) -> float:
        """The progress rate for this tick from the (N, 2) positions and velocities and the (K, N, 2)
        planned targets at `times_s` (taken at `predict_rate`), all in the mission frame."""
        if xy.shape[0] < 2:
            return 1.0
        # the vehicles' accuracy counts in full when held (what is left is noise that holding cannot
        # remove), not at all at full rate (a shortfall while moving may be a pair closing in)
        accuracy = None if self.accuracy_m is None else self.accuracy_m * (1.0 - self.current)
        d, a, b = predicted_min_distance(xy, vel, planned, times_s, self.current / self.predict_rate,
                                         overshoot=OVERSHOOT, accuracy_m=accuracy)
        self.min_predicted_m = min(self.min_predicted_m, d)
        threshold = self.separation_m + self.margin_m
        if d < threshold:
            slew = BRAKE_PER_S if d < self.separation_m else SLOW_PER_S
            self.current = max(0.0, self.current - slew * dt_s)
        elif d > threshold + self.margin_m / 2.0:
            self.current = min(1.0, self.current + RESUME_PER_S * dt_s)
        r = self.current
        state = "free" if r > _SLOWED_BELOW else "hold" if r == 0.0 else "slow"
        if state != "free":
            self.slowed_s += dt_s
            self.min_rate = min(self.min_rate, r)
        if state != self.state:
            self._transition(state, now_s, d, self.sysids[a], self.sysids[b])
        self.held_since_s = (now_s if self.held_since_s is None else self.held_since_s) \
            if state == "hold" else None
        return r

    def stuck(self, now_s: float) -> str | None:
        """Why the flight should give up: a hold that has lasted HOLD_GIVE_UP_S without recovering."""
        if self.held_since_s is None or now_s - self.held_since_s < HOLD_GIVE_UP_S:
            return None
        pair = "-".join(str(s) for s in self._log[-1]["pair"])  # type: ignore[attr-defined]
        return (f"separation guard: held {now_s - self.held_since_s:.0f} s without recovering "
                f"(sysids {pair}, closest predicted {self.min_predicted_m:.2f} m, "
                f"d_sep {self.separation_m:g} m)")

    def _transition(self, state: str, now_s: float, d: float, a: int, b: int) -> None:
        if self.state == "free":
            self.interventions += 1
        if state == "hold":
            self.holds += 1
        text = {"free": "separation guard: recovered, progress free",
                "slow": "separation guard: progress slowed",
                "hold": "separation guard: progress held"}[state]
        detail = f"{text} (sysids {a}-{b} predicted {d:.2f} m, d_sep {self.separation_m:g} m)"
        self.event(None, detail, level="INFO" if state == "free" else "WARN")
        self._log.append({"t_s": round(now_s, 3), "state": state, "pair": [a, b], "predicted_m": round(d, 3)})
        self.state = state

    def as_dict(self) -> dict[str, object]:
        return {"margin_m": round(self.margin_m, 3), "horizon_s": HORIZON_S,
                "interventions": self.interventions, "holds": self.holds,
                "slowed_s": round(self.slowed_s, 3), "min_rate": round(self.min_rate, 3),
                "min_predicted_m": None if math.isinf(d := self.min_predicted_m) else round(d, 3),
                "events": list(self._log)}
