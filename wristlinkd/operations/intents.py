"""What the operations ask the vehicle link to do (the link carries them out).

The operations never send a byte: they return these, in order, and the link
(:class:`~wristlinkd.adapters.vehicle.engine.LinkEngine` and its backends)
executes them: encode and write a COMMAND_LONG, call MAVSDK, put an event on
the daemon's channel, log a line. A command's outcome comes back as
:meth:`~wristlinkd.operations.machine.VehicleOperations.command_done`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from wristlinkd.core.events import VehicleEvent

__all__ = [
    "Action",
    "CancelCommand",
    "Identified",
    "Intent",
    "LinkUp",
    "Note",
    "RcOverride",
    "Report",
    "SendCommand",
    "TelemetryChanged",
    "WrongAutopilot",
]

#: Note levels (the numbers of Python's logging levels).
DEBUG = 10
INFO = 20
WARNING = 30
ERROR = 40


class Action(Enum):
    """A command that MAVSDK's Action plugin has its own call for."""

    ARM = "arm"
    LAND = "land"
    HOLD = "hold"


@dataclass(frozen=True, slots=True)
class SendCommand:
    """Send a COMMAND_LONG until it is acknowledged (the backend's retries).

    Attributes:
        key: names this request in ``command_done``.
        name: the command in words, the first words of a failure's reason.
        command: the MAV_CMD number.
        params: param1..param7.
        action: the MAVSDK Action call that does the same, if there is one.
    """

    key: int
    name: str
    command: int
    params: tuple[float, ...]
    action: Action | None = None


@dataclass(frozen=True, slots=True)
class CancelCommand:
    """Stop sending request ``key``: nobody waits for it any more."""

    key: int


@dataclass(frozen=True, slots=True)
class Report:
    """Put ``event`` on the daemon's event channel."""

    event: VehicleEvent


@dataclass(frozen=True, slots=True)
class TelemetryChanged:
    """The telemetry changed; ``urgent``: a state flag (arming, mode...)."""

    urgent: bool


@dataclass(frozen=True, slots=True)
class Identified:
    """The vehicle is this system and component: speak to it from now on."""

    system_id: int
    component_id: int


@dataclass(frozen=True, slots=True)
class WrongAutopilot:
    """The vehicle runs another flight stack than configured (the start fails)."""

    problem: str


@dataclass(frozen=True, slots=True)
class LinkUp:
    """The link came up: the first heartbeat (``first``) or after a loss."""

    first: bool


@dataclass(frozen=True, slots=True)
class RcOverride:
    """Stream RC_CHANNELS_OVERRIDE with this roll (us), or release (``None``)."""

    roll_us: int | None


@dataclass(frozen=True, slots=True)
class Note:
    """A line for the log at ``level`` (Python logging's numbers)."""

    level: int
    text: str


Intent = (
    SendCommand
    | CancelCommand
    | Report
    | TelemetryChanged
    | Identified
    | WrongAutopilot
    | LinkUp
    | RcOverride
    | Note
)
