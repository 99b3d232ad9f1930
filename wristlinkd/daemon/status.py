"""The status JSON's pieces: finite numbers, the last answer, the watch link.

The status listener serves one snapshot of the daemon (``/status``, and the
dashboard's ``/v1/live`` push); these turn the core's values into the
JSON-ready data it holds.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

from wristlinkd.core.effects import PushState
from wristlinkd.core.peers import WatchLinkStatus
from wristlinkd.core.streams import StreamMonitor

__all__ = ["answer_json", "finite_json", "watch_status"]


def finite_json(value: Any) -> Any:
    """Return ``value`` with NaN and infinities replaced by None (JSON has neither).

    A correlation over a perfectly still window is NaN, for one.
    """
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_json(v) for v in value]
    return value


#: Peer events in the status JSON (the registry keeps 200; the push is 10 Hz).
_STATUS_EVENTS = 20


def answer_json(state: PushState | None) -> dict[str, Any] | None:
    """Return what the machine answered to the last gesture (taken or refused)."""
    if state is None or state.gesture is None:
        return None
    return {
        "gesture": state.gesture.value,
        "accepted": state.accepted,
        "message": state.message,
    }


def watch_status(status: WatchLinkStatus, streams: StreamMonitor) -> dict[str, Any]:
    """Return the watch link's status as JSON-ready data.

    ``rejected`` is keyed ``"transport/code"`` (JSON keys are strings), roles
    are names, and only the latest events are included. ``streams`` says
    what each connected watch streams (rate, sensors, the warnings that
    hold); ``notices`` are the latest stream and app notices.
    """
    plain = asdict(status)
    plain["streams"] = [asdict(r) for r in streams.reports()]
    plain["notices"] = [asdict(n) for n in streams.recent()][-_STATUS_EVENTS:]
    plain["rejected"] = {
        f"{transport}/{code}": count
        for (transport, code), count in status.rejected.items()
    }
    plain["events"] = plain["events"][-_STATUS_EVENTS:]
    for peer, info in zip(plain["peers"], status.peers, strict=True):
        peer["role"] = info.role.name.lower()
    return plain
