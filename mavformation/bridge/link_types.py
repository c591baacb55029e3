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
from mavformation.bridge.signing import SigningKey


@dataclass(frozen=True, slots=True)
class LinkOptions:
    """Timing and identity of a vehicle link (all times on the ground's monotonic clock)."""

    gcs_sysid: int = GCS_SYSID
    gcs_compid: int = GCS_COMPID
    heartbeat_period_s: float = 1.0
    stale_timeout_s: float = 3.0  # vehicle seconds without HEARTBEAT (MAVSDK's disconnect threshold)
    stale_floor_wall_s: float = 0.3  # ... but never less than this on the ground clock (scheduling jitter)
    # Commands and parameter exchanges (operations.py): resent after command_timeout_s vehicle seconds
    # (MAVSDK: 0.5 s), each wait command_backoff times longer, at most command_max_interval_s, until the
    # effect is observed or command_deadline_s ground seconds passed. At 30 % loss each way a command and
    # its confirmation both get through with p ~ 0.5 per send: 10 s of resends fail ~1e-5 of the time.
    command_timeout_s: float = 0.5
    command_backoff: float = 1.5
    command_max_interval_s: float = 2.0
    command_deadline_s: float = 10.0
    in_progress_timeout_s: float = 5.0  # ground seconds an IN_PROGRESS ACK holds the resends
    refusal_grace_s: float = 1.5  # vehicle s: a refused retry is success if the state shows it by then
    statustext_keep: int = 100
    signing: SigningKey | None = None  # the fleet key: sign everything, accept only signed telemetry

    def __post_init__(self) -> None:
        for name in ("heartbeat_period_s", "stale_timeout_s", "command_timeout_s", "command_max_interval_s",
                     "command_deadline_s", "refusal_grace_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"LinkOptions.{name} must be > 0, got {getattr(self, name)!r}")
        if not self.command_backoff >= 1.0:
            raise ValueError(f"LinkOptions.command_backoff must be >= 1, got {self.command_backoff!r}")


@dataclass(slots=True)
class Waiter:
    """A request waiting for the first received message that satisfies ``predicate``."""

    predicate: Callable[[Message], bool]
    future: asyncio.Future[Message]
