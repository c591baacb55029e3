"""What a vehicle link and its operations share: the link's options and the waiter a request
registers for its answer.

`link.py` (transport, receive path, state) and `operations.py` (requests that await answers) both
import this module; neither imports the other's internals, and only `link.py` imports `operations.py`.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass

from mavformation.bridge.codec import GCS_COMPID, GCS_SYSID, Message


@dataclass(frozen=True, slots=True)
class LinkOptions:
    """Timing and identity of a vehicle link (all times on the ground's monotonic clock)."""

    gcs_sysid: int = GCS_SYSID
    gcs_compid: int = GCS_COMPID
    heartbeat_period_s: float = 1.0
    stale_timeout_s: float = 3.0  # vehicle seconds without HEARTBEAT (MAVSDK's disconnect threshold)
    stale_floor_wall_s: float = 0.3  # ... but never less than this on the ground clock (scheduling jitter)
    command_timeout_s: float = 0.5  # per send; MAVSDK resends every 0.5 s
    # 6 sends (MAVSDK: 4): at 10 % loss each way a command then fails ~5e-5 of the time instead of
    # ~1e-3, which matters over the ~10 commands per vehicle of a flight; PX4 dedups retries
    command_attempts: int = 6
    in_progress_timeout_s: float = 5.0
    confirm_timeout_s: float = 3.0  # HEARTBEAT confirmation of a mode change / arming
    statustext_keep: int = 100

    def __post_init__(self) -> None:
        for name in ("heartbeat_period_s", "stale_timeout_s", "command_timeout_s", "confirm_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"LinkOptions.{name} must be > 0, got {getattr(self, name)!r}")
        if self.command_attempts < 1:
            raise ValueError(f"LinkOptions.command_attempts must be >= 1, got {self.command_attempts}")


@dataclass(slots=True)
class Waiter:
    """A request waiting for the first received message that satisfies ``predicate``."""

    predicate: Callable[[Message], bool]
    future: asyncio.Future[Message]
