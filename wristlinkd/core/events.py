"""Inputs to the core: past-tense events from the watch side and the vehicle side.

Vehicle backends turn link loss, rejected commands and timeouts into these
events instead of raising (STYLE.md section 6); the machine handles them like
any other input.
"""

from __future__ import annotations

from dataclasses import dataclass

from wristlinkd.core.machine_types import FlipDirection, Gesture
from wristlinkd.core.telemetry import VehicleTelemetry

__all__ = [
    "CommandRejected",
    "Event",
    "FlipCompleted",
    "FlipFailed",
    "GestureRecognised",
    "HoldRequested",
    "LandingCompleted",
    "LandingFailed",
    "TakeoffCompleted",
    "TakeoffFailed",
    "TelemetryUpdated",
    "VehicleEvent",
    "VehicleLinkLost",
    "VehicleLinkRestored",
    "WatchLost",
    "WatchRecovered",
]


@dataclass(frozen=True, slots=True)
class GestureRecognised:
    """The recogniser spotted a gesture that maps to a machine input.

    Attributes:
        gesture: the machine input it maps to.
        label: the model's own label (e.g. ``"circle_cw"``).
        score: the recogniser's confidence, in the method's own units.
    """

    gesture: Gesture
    label: str = ""
    score: float = 1.0


@dataclass(frozen=True, slots=True)
class WatchLost:
    """No fresh valid sample arrived within ``watch_timeout_s``."""


@dataclass(frozen=True, slots=True)
class WatchRecovered:
    """Fresh samples arrive again after a :class:`WatchLost`."""


@dataclass(frozen=True, slots=True)
class HoldRequested:
    """Someone asked for an immediate hold (dashboard button, shutdown)."""

    reason: str


@dataclass(frozen=True, slots=True)
class TelemetryUpdated:
    """The vehicle backend has a new telemetry snapshot."""

    telemetry: VehicleTelemetry


@dataclass(frozen=True, slots=True)
class VehicleLinkLost:
    """No heartbeat from the vehicle within the configured timeout."""

    reason: str = "no heartbeat"


@dataclass(frozen=True, slots=True)
class VehicleLinkRestored:
    """Heartbeats arrive again."""


@dataclass(frozen=True, slots=True)
class TakeoffCompleted:
    """The vehicle reached its takeoff height and hovers."""

    height_m: float


@dataclass(frozen=True, slots=True)
class TakeoffFailed:
    """The takeoff was refused or did not complete."""

    reason: str


@dataclass(frozen=True, slots=True)
class LandingCompleted:
    """The vehicle is on the ground (and, where the firmware does it, disarmed)."""


@dataclass(frozen=True, slots=True)
class LandingFailed:
    """The landing was refused or did not complete (the vehicle may still fly)."""

    reason: str


@dataclass(frozen=True, slots=True)
class FlipCompleted:
    """A flip finished and the vehicle is back under offboard / guided control."""

    direction: FlipDirection


@dataclass(frozen=True, slots=True)
class FlipFailed:
    """A flip was refused or did not finish; the vehicle is back in hold."""

    direction: FlipDirection
    reason: str


@dataclass(frozen=True, slots=True)
class CommandRejected:
    """The autopilot refused, or never acknowledged, a command.

    Attributes:
        command: what was asked, e.g. ``"hold"`` or ``"set_mode GUIDED"``.
        reason: the autopilot's result or our timeout, in words.
    """

    command: str
    reason: str


VehicleEvent = (
    TelemetryUpdated
    | VehicleLinkLost
    | VehicleLinkRestored
    | TakeoffCompleted
    | TakeoffFailed
    | LandingCompleted
    | LandingFailed
    | FlipCompleted
    | FlipFailed
    | CommandRejected
)

Event = GestureRecognised | WatchLost | WatchRecovered | HoldRequested | VehicleEvent
