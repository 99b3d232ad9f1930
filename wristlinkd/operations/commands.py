"""What the daemon asks of the vehicle link, in words and as failure events."""

from __future__ import annotations

from dataclasses import dataclass

from wristlinkd.core.effects import Flip, Hold, Land, Takeoff, VehicleCommand
from wristlinkd.core.events import (
    CommandRejected,
    FlipFailed,
    LandingFailed,
    TakeoffFailed,
    VehicleEvent,
)

__all__ = ["LinkCommand", "Loiter", "command_name", "failure_event"]


@dataclass(frozen=True, slots=True)
class Loiter:
    """Hand the vehicle to the autopilot's own position hold (shutdown).

    Unlike :class:`~wristlinkd.core.effects.Hold`, this needs no setpoints
    from us afterwards: PX4 goes to AUTO.LOITER; ArduCopter stays in GUIDED,
    which brakes and holds when the stream stops (its LOITER would follow
    the RC throttle, and SITL's idle throttle input descends).
    """


LinkCommand = VehicleCommand | Loiter


def command_name(command: LinkCommand) -> str:
    """Return a command in words, as logs and CommandRejected name it."""
    match command:
        case Takeoff(height_m=h):
            return f"takeoff to {h:.1f} m"
        case Land():
            return "land"
        case Hold():
            return "hold"
        case Loiter():
            return "loiter"
        case _:
            return f"flip {command.direction.value}"


def failure_event(command: LinkCommand, reason: str) -> VehicleEvent:
    """Return the event that reports ``command`` failing for ``reason``."""
    match command:
        case Takeoff():
            return TakeoffFailed(reason)
        case Land():
            return LandingFailed(reason)
        case Flip(direction=d):
            return FlipFailed(d, reason)
    return CommandRejected(command_name(command), reason)
