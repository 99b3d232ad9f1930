"""The built-in simulator: a quadrotor that speaks MAVLink like ArduCopter or PX4.

:mod:`~wristlinkd.sim.physics` (the airframe), :mod:`~wristlinkd.sim.emulator`
(what both firmwares share, with :mod:`~wristlinkd.sim.telemetry`,
:mod:`~wristlinkd.sim.params` and :mod:`~wristlinkd.sim.wire`),
:mod:`~wristlinkd.sim.arducopter` (with its :mod:`~wristlinkd.sim.radio`) and
:mod:`~wristlinkd.sim.px4` (each firmware), :mod:`~wristlinkd.sim.peer` (the
process: sockets, clock, scripted faults). The factories below pick a
flavour's airframe and firmware.
"""

from __future__ import annotations

from typing import Any

from wristlinkd.sim.arducopter import CopterMode, EmulatedArduCopter
from wristlinkd.sim.emulator import Autopilot, AutopilotSettings, EmulatedAutopilot
from wristlinkd.sim.physics import ARDUCOPTER_DYNAMICS, PX4_DYNAMICS, Quadrotor
from wristlinkd.sim.px4 import EmulatedPx4, Px4Mode

__all__ = [
    "Autopilot",
    "AutopilotSettings",
    "CopterMode",
    "EmulatedArduCopter",
    "EmulatedAutopilot",
    "EmulatedPx4",
    "Px4Mode",
    "make_autopilot",
    "make_vehicle",
]


def make_vehicle(flavour: Autopilot, **kwargs: Any) -> Quadrotor:
    """Return a :class:`Quadrotor` with the flavour's dynamics.

    Keyword arguments go to :class:`Quadrotor` (``battery``, ``environment``).
    """
    dynamics = ARDUCOPTER_DYNAMICS if flavour is Autopilot.ARDUPILOT else PX4_DYNAMICS
    return Quadrotor(dynamics, **kwargs)


def make_autopilot(
    settings: AutopilotSettings, vehicle: Quadrotor, now: float
) -> EmulatedAutopilot:
    """Return the flavour's emulated autopilot, powered on at ``now``."""
    cls: type[EmulatedAutopilot] = (
        EmulatedArduCopter if settings.flavour is Autopilot.ARDUPILOT else EmulatedPx4
    )
    return cls(settings, vehicle, now)
