"""The flight's view of link security: what each vehicle's link refused, as events and a summary block.

The bridge does the refusing (signing gate in `bridge/codec.py`, address binding and the position
plausibility gate in `bridge/guard.py`); this module reports it: `watch_rejections` posts an event
whenever a vehicle's count of refused frames grows (at most once per `period_wall_s`), and `security`
is the `security` block of summary.json.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from mavformation.bridge import Fleet, VehicleLink

Event = Callable[..., None]  # _Flight._event(sysid, text, level=...)
REASONS = ("unsigned", "bad_signature", "replayed", "wrong_address", "implausible")


def rejected(link: VehicleLink) -> dict[str, int]:
    """Frames this link refused, by reason."""
    stats, guard = link.codec.stats, link.guard
    return {"unsigned": stats.unsigned, "bad_signature": stats.bad_signature, "replayed": stats.replayed,
            "wrong_address": guard.wrong_address, "implausible": guard.implausible}


def security(fleet: Fleet | None, signing: bool) -> dict[str, object]:
    """summary.json's `security`: signing on/off and, per sysid, the frames refused by reason."""
    per_vehicle = {} if fleet is None else {
        str(fleet.sysids[i]): rejected(fleet.link(i)) for i in range(len(fleet))}
    totals = {r: sum(v[r] for v in per_vehicle.values()) for r in REASONS}
    return {"signing": signing, "rejected": totals, "rejected_by_sysid": per_vehicle}


async def watch_rejections(fleet: Fleet, event: Event, period_wall_s: float = 1.0) -> None:
    """Post a WARN event for every vehicle whose refused frames grew since the last look."""
    seen = [sum(rejected(fleet.link(i)).values()) for i in range(len(fleet))]
    while True:
        await asyncio.sleep(period_wall_s)
        for i in range(len(fleet)):
            counts = rejected(fleet.link(i))
            total = sum(counts.values())
            if total > seen[i]:
                what = ", ".join(f"{r} {n}" for r, n in counts.items() if n)
                event(fleet.sysids[i], f"link refused {total - seen[i]} frames (so far: {what})",
                      level="WARN")
                seen[i] = total
