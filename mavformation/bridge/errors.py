"""The bridge's command failure: which command, on which vehicle, with which result."""

from __future__ import annotations

from mavformation.bridge.codec import command_name, result_name
from mavformation.errors import CommandError


class CommandFailedError(CommandError):
    """A command (or param exchange) was refused or never acknowledged.

    Attributes:
        command:  MAV_CMD number (None for a parameter exchange).
        sysid:    the vehicle.
        result:   MAV_RESULT of the final ACK, or None if none arrived.
        detail:   what happened, for people.
    """

    def __init__(self, command: int | None, sysid: int, result: int | None, detail: str = "") -> None:
        self.command = command
        self.sysid = sysid
        self.result = result
        self.detail = detail
        what = command_name(command) if command is not None else "parameter"
        outcome = result_name(result) if result is not None else "no answer"
        text = f"{what} on sysid {sysid}: {outcome}"
        if detail:
            text += f" ({detail})"
        super().__init__(text)

    @property
    def temporarily_rejected(self) -> bool:
        """PX4's 'not now' (e.g. OFFBOARD before a setpoint stream): worth retrying later."""
        return self.result == 1
