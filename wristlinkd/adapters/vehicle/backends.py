"""Pick a vehicle backend by its configuration name."""

from __future__ import annotations

from typing import Literal

from wristlinkd.adapters.vehicle.base import VehicleLink, VehicleLinkSettings
from wristlinkd.adapters.vehicle.mavlink import MavlinkLink
from wristlinkd.adapters.vehicle.tlog import TlogWriter

__all__ = ["create_link"]


def create_link(
    backend: Literal["mavlink", "mavsdk"],
    settings: VehicleLinkSettings,
    *,
    tlog: TlogWriter | None = None,
) -> VehicleLink:
    """Return the ``[vehicle] backend`` named, not yet started.

    The MAVSDK backend is imported only when asked for: ``mavsdk`` is an
    optional extra (``pip install 'wristlinkd[mavsdk]'``).

    Raises:
        ValueError: the backend cannot drive this vehicle (MAVSDK with
            ArduPilot or a signing key).
        ModuleNotFoundError: ``mavsdk`` is not installed.
    """
    if backend == "mavsdk":
        from wristlinkd.adapters.vehicle.mavsdk import MavsdkLink

        return MavsdkLink(settings, tlog=tlog)
    return MavlinkLink(settings, tlog=tlog)
