"""Stream results written out by hand, for the scoring and false-command tests."""

from __future__ import annotations

from wristlinkd.core.recogniser import Detection
from wristlinkd.core.recording import GestureEvent
from wristlinkd.learning.scoring import StreamResult

__all__ = ["stream_result"]


def stream_result(
    events: list[tuple[float, float, str]],
    detections: list[tuple[str, float]],
    source: str,
    duration_s: float = 60.0,
) -> StreamResult:
    """Return one recording's result: ``(start_ms, end_ms, label)`` events
    (their motion ending with them) and ``(label, watch_time_ms)`` detections."""
    return StreamResult(
        name="r",
        source=source,
        subject="1",
        events=tuple(GestureEvent(a, b, label) for a, b, label in events),
        detections=tuple(Detection(label, 0.9, t) for label, t in detections),
        duration_s=duration_s,
        motion_end_ms=tuple(b for _, b, _ in events),
    )
