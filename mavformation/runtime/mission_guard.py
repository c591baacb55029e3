"""The mission-mode separation guard: while a pair is predicted to come too close, pause the vehicle
whose stop opens it (usually the one ahead of its schedule), continue it once flying on is clear.

Vehicles flying their own waypoint plans share no feedback: one that falls behind in a turn stays
behind, and the formation's shape is only what it is at equal *schedule times*. So every tick the guard
first estimates each vehicle's schedule time τ_i — where along its own planned track it is, projected
onto the time-aligned legs its plan flies, near the previous estimate — then predicts every pair with
the offboard guard's prediction (`guard.predicted_min_distance`, its horizon): each vehicle's position
plus its own track's motion from τ_i over the horizon, keeping its offset from the track, and for a
paused vehicle its braking to a stop (`BRAKE_S`). When the closest predicted pair is below d_sep +
margin (the offboard guard's band), the one of the two whose pause raises that prediction most, by at
least `IMPROVE_M`, is paused (`VehicleLink.pause_mission`: it brakes to a stop and holds) and the
other flies on; a pause that would not help (two vehicles side by side in a squeeze, or one about to
fly into the other's stopping place) is not made. A paused vehicle continues once the prediction with
it flying again is clear (band plus half the margin), once the one it let pass has finished, or once
it is `CONTINUE_LEAD_S` behind that one on the schedule. A pause that lasts `PAUSE_GIVE_UP_S` aborts
the flight: the plans leave the pair no room.

`decide` is pure apart from its own bookkeeping; the monitor (mission_mode.py) sends the commands and
reports every pause and continue as an event (summary and Rerun recording); `as_dict` sums them up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mavformation.runtime.guard import FloatArray, horizon_s, predicted_min_distance

IMPROVE_M = 0.03  # a pause must open the closest predicted pair by this much to be worth it
CONTINUE_LEAD_S = 0.5  # a paused vehicle this far behind the one it let pass continues regardless
PAUSE_GIVE_UP_S = 20.0
# a paused vehicle stops within about v * BRAKE_S: the time constant of a position loop braking on its
# stop point (1 / MPC_XY_P, 1 / PSC_POSXY_P ~ 1 s); an autopilot braking harder stops shorter, which
# only makes a pause help more than predicted
BRAKE_S = 1.05
_BACK_S = 0.3  # the schedule estimate never moves back further than this per tick, or forward past
_AHEAD_S = 1.5  # this (a vehicle cannot fly its plan faster than ~1.5x): the projection stays local


@dataclass(frozen=True, slots=True)
class Tracks:
    """Every vehicle's planned track: times (T,) in flight seconds from the mission start and the
    (T, N, 2) positions at them (mission frame)."""

    times_s: FloatArray
    positions_m: FloatArray

    def at(self, tau_s: FloatArray) -> FloatArray:
        """(N, 2) each vehicle i at its own schedule time tau_s[i] (clamped to the plan)."""
        t = np.clip(tau_s, self.times_s[0], self.times_s[-1])
        k = np.clip(np.searchsorted(self.times_s, t, side="right") - 1, 0, self.times_s.size - 2)
        w = ((t - self.times_s[k]) / (self.times_s[k + 1] - self.times_s[k]))[:, None]
        n = np.arange(self.positions_m.shape[1])
        out = (1.0 - w) * self.positions_m[k, n] + w * self.positions_m[k + 1, n]
        return np.asarray(out, dtype=np.float64)

    def project(self, xy: FloatArray, tau_s: FloatArray) -> FloatArray:
        """(N,) schedule times: each vehicle's nearest point of its track within [τ - _BACK_S, τ +
        _AHEAD_S] of its previous estimate `tau_s` (segments between samples, interpolated)."""
        out = np.empty_like(tau_s)
        times = self.times_s
        for i in range(xy.shape[0]):
            lo = max(int(np.searchsorted(times, tau_s[i] - _BACK_S)) - 1, 0)
            hi = min(int(np.searchsorted(times, tau_s[i] + _AHEAD_S)) + 1, times.size - 1)
            a, b = self.positions_m[lo:hi, i], self.positions_m[lo + 1:hi + 1, i]
            seg = b - a
            w = np.clip(np.sum((xy[i] - a) * seg, axis=1) / np.maximum(np.sum(seg * seg, axis=1), 1e-12),
                        0.0, 1.0)
            gap = np.hypot(*(a + w[:, None] * seg - xy[i]).T)
            k = int(np.argmin(gap))
            out[i] = times[lo + k] + w[k] * (times[lo + k + 1] - times[lo + k])
        return np.asarray(np.clip(out, tau_s - _BACK_S, tau_s + _AHEAD_S), dtype=np.float64)


@dataclass(frozen=True, slots=True)
class Decision:
    """What to command this tick: indices to pause and to continue."""

    pause: tuple[int, ...] = ()
    resume: tuple[int, ...] = ()


@dataclass(slots=True)
class MissionGuard:
    """The decision between ticks (`decide`) and its record; indices are formation order."""

    tracks: Tracks
    separation_m: float
    margin_m: float
    sysids: tuple[int, ...]
    brake_s: float = BRAKE_S
    tau_s: FloatArray = field(init=False)
    waiting_for: dict[int, int] = field(default_factory=dict)  # paused index -> the one it let pass
    paused_since_s: dict[int, float] = field(default_factory=dict)
    paused_s: FloatArray = field(init=False)
    pauses: int = 0
    min_predicted_m: float = math.inf
    log: list[dict[str, object]] = field(default_factory=list)
    _horizon: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.tau_s = np.zeros(len(self.sysids))
        self.paused_s = np.zeros(len(self.sysids))
        self._horizon = horizon_s()

    def predict(self, xy: FloatArray, vel: FloatArray, paused: frozenset[int]) -> tuple[float, int, int]:
        """(closest predicted pair distance, i, j) with the vehicles in `paused` braking to a stop (a
        first-order stop with time constant `brake_s`) and every other one flying its plan on from its
        schedule time, keeping its offset
        from the track. No velocity error is carried (it is the offboard guard's term for a loop that
        corrects it within a second): a vehicle in AUTO flies straight legs, so its velocity differs
        from the smooth reference's by construction while its position stays on the plan."""
        h = self._horizon
        planned = np.stack([self.tracks.at(self.tau_s + t) for t in h])
        braking = self.brake_s * (1.0 - np.exp(-h / self.brake_s))
        for i in paused:
            planned[:, i] = xy[i] + braking[:, None] * vel[i]
        return predicted_min_distance(xy, (planned[1] - planned[0]) / h[1], planned, h)

    def decide(self, xy: FloatArray, vel: FloatArray, *, now_s: float, dt_s: float,
               finished: np.ndarray) -> Decision:
        """This tick's pauses and continues from the (N, 2) positions and velocities at flight time
        `now_s` (seconds since the missions started); `finished` (N,) vehicles done with their plan."""
        self.tau_s = self.tracks.project(xy, self.tau_s)
        threshold = self.separation_m + self.margin_m
        paused = frozenset(self.waiting_for)
        for i in paused:
            self.paused_s[i] += dt_s
        resume = []
        for i in sorted(paused):
            flying, _, _ = self.predict(xy, vel, paused - {i})
            if finished[self.waiting_for[i]] or flying >= threshold + self.margin_m / 2.0 \
                    or self.tau_s[i] - self.tau_s[self.waiting_for[i]] <= -CONTINUE_LEAD_S:
                self._note(now_s, "continue", i, self.waiting_for.pop(i), predicted_m=flying)
                self.paused_since_s.pop(i)
                resume.append(i)
        paused = frozenset(self.waiting_for)
        d, a, b = self.predict(xy, vel, paused)
        self.min_predicted_m = min(self.min_predicted_m, d)
        if xy.shape[0] < 2 or d >= threshold:
            return Decision(resume=tuple(resume))
        # pause the one of the pair whose stop opens the prediction most (usually the one ahead of its
        # schedule), if that helps at all
        options = [(self.predict(xy, vel, paused | {i})[0], i) for i in (a, b)
                   if i not in paused and not finished[i]]
        if not options:
            return Decision(resume=tuple(resume))
        best, lead = max(options)
        if best < d + IMPROVE_M:
            return Decision(resume=tuple(resume))
        self.waiting_for[lead] = b if lead == a else a
        self.paused_since_s[lead] = now_s
        self.pauses += 1
        self._note(now_s, "pause", lead, self.waiting_for[lead], predicted_m=d)
        return Decision(pause=(lead,), resume=tuple(resume))

    def stuck(self, now_s: float) -> str | None:
        """Why the flight should give up: a pause that has lasted `PAUSE_GIVE_UP_S`."""
        for i, since in self.paused_since_s.items():
            if now_s - since >= PAUSE_GIVE_UP_S:
                return (f"mission guard: sysid {self.sysids[i]} paused {now_s - since:.0f} s waiting for "
                        f"sysid {self.sysids[self.waiting_for[i]]} (d_sep {self.separation_m:g} m)")
        return None

    def describe(self, entry: dict[str, object]) -> str:
        """The event text of one log entry."""
        lead = f"{entry['lead_s']:+.2f} s on its schedule against sysid {entry['waits_for']}"
        if entry["action"] == "pause":
            return (f"mission guard: paused ({lead}; pair predicted {entry['predicted_m']:.2f} m, "
                    f"d_sep {self.separation_m:g} m)")
        return f"mission guard: continued ({lead}; predicted {entry['predicted_m']:.2f} m flying)"

    def _note(self, now_s: float, action: str, i: int, other: int, *, predicted_m: float) -> None:
        entry: dict[str, object] = {"t_s": round(now_s, 3), "action": action, "sysid": self.sysids[i],
                                    "waits_for": self.sysids[other],
                                    "lead_s": round(float(self.tau_s[i] - self.tau_s[other]), 3)}
        entry["predicted_m"] = round(predicted_m, 3)
        self.log.append(entry)

    def as_dict(self) -> dict[str, object]:
        return {"margin_m": round(self.margin_m, 3), "pauses": self.pauses,
                "paused_s": {str(s): round(float(p), 3)
                             for s, p in zip(self.sysids, self.paused_s, strict=True)},
                "min_predicted_m": None if math.isinf(d := self.min_predicted_m) else round(d, 3),
                "events": list(self.log)}
