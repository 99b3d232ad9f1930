"""Where the daemon's CPU goes, by stage of the hot path, from py-spy's stacks.

``bench latency --profile DIR`` runs ``py-spy record --format raw`` on the
daemon for the measured window (sampling from outside: no tracing hook in
the daemon, so no distortion of the many small calls an asyncio process
makes), then :func:`breakdown` assigns each sampled stack to one stage and
spreads the measured CPU per sample over the stages in proportion.

A stack belongs to the stage of its innermost wristlinkd frame that names
one (the table :data:`RULES`, by file and function), so libraries count for
whoever called them: pydantic's validation under ``decode_packet`` is
decoding, pymavlink's packing and asyncio's socket write under ``stream()``
are the setpoint going out. A stack with no such frame belongs to its
innermost library frame that names a stage (:data:`LIBRARY_RULES`):
websockets' frame parser is the WebSocket layer, asyncio with nothing of
ours below it is the event loop itself. Samples in ``epoll_wait`` are left
out of the spread and counted apart: py-spy counts a thread as active when
it is runnable, and on a loaded machine a thread woken in ``epoll_wait``
waits there for a core.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping

__all__ = ["EPOLL", "LIBRARY_RULES", "RULES", "STAGES", "breakdown", "classify"]

#: Stages in hot-path order (the README's table follows it).
STAGES = (
    "websocket frames",
    "decode and validate",
    "peer policy",
    "inbox",
    "fusion",
    "recognition",
    "interaction and control law",
    "control loop",
    "setpoint out (MAVLink encode, send, flight log)",
    "vehicle in (MAVLink parse, telemetry)",
    "metrics, traces, latency records",
    "downlink to watches",
    "status and dashboard",
    "event loop (asyncio)",
    "other",
)
EPOLL = "waiting in epoll (left out)"

#: ``(file suffix, function prefixes or () for any, stage)``, first match wins
#: for a frame; frames are tried from the innermost out.
Rule = tuple[str, tuple[str, ...], str]
RULES: tuple[Rule, ...] = (
    (
        "wristlinkd/core/protocol/",
        ("encode_", "haptic_message", "state_message", "_short", "_finish"),
        "downlink to watches",
    ),
    ("wristlinkd/core/protocol/", (), "decode and validate"),
    ("wristlinkd/core/sample_decoder.py", (), "decode and validate"),
    ("wristlinkd/core/peers.py", (), "peer policy"),
    ("wristlinkd/core/fusion.py", (), "fusion"),
    ("wristlinkd/core/signals.py", (), "fusion"),
    ("wristlinkd/core/matcher.py", (), "recognition"),
    ("wristlinkd/core/resample.py", (), "recognition"),
    ("wristlinkd/core/spotter.py", (), "recognition"),
    ("wristlinkd/core/recogniser.py", (), "recognition"),
    ("wristlinkd/core/runner.py", (), "interaction and control law"),
    ("wristlinkd/core/machine.py", (), "interaction and control law"),
    ("wristlinkd/core/control.py", (), "interaction and control law"),
    ("wristlinkd/core/haptics.py", (), "interaction and control law"),
    ("wristlinkd/daemon/metrics.py", (), "metrics, traces, latency records"),
    ("wristlinkd/daemon/trace.py", (), "metrics, traces, latency records"),
    ("wristlinkd/daemon/latency.py", (), "metrics, traces, latency records"),
    ("wristlinkd/daemon/recorder.py", (), "metrics, traces, latency records"),
    ("prometheus_client/", (), "metrics, traces, latency records"),
    ("wristlinkd/daemon/root.py", ("_Observer",), "metrics, traces, latency records"),
    ("wristlinkd/daemon/root.py", ("_Sink",), "inbox"),
    ("wristlinkd/daemon/root.py", ("_Downlink",), "downlink to watches"),
    (
        "wristlinkd/daemon/root.py",
        ("_Daemon.snapshot", "_Daemon._snapshot", "finite_json", "watch_status"),
        "status and dashboard",
    ),
    (
        "wristlinkd/daemon/root.py",
        ("_Daemon._pump_vehicle",),
        "vehicle in (MAVLink parse, telemetry)",
    ),
    ("wristlinkd/core/inbox.py", (), "inbox"),
    ("wristlinkd/daemon/loop.py", (), "control loop"),
    (
        "wristlinkd/adapters/vehicle/",
        (
            "LinkEngine.stream",
            "MavlinkLink._send",
            "setpoint_frame",
            "setpoint_fields",
            "TlogWriter",
            "_Stream.send",
            "_Datagram.send",
            "flu_to_body_ned",
        ),
        "setpoint out (MAVLink encode, send, flight log)",
    ),
    ("wristlinkd/adapters/vehicle/", (), "vehicle in (MAVLink parse, telemetry)"),
    (
        "wristlinkd/adapters/watch_ws.py",
        ("WatchWebSocketServer.push", "WatchWebSocketServer._writer"),
        "downlink to watches",
    ),
    ("wristlinkd/adapters/watch_ws.py", (), "websocket frames"),
    ("wristlinkd/adapters/watch_udp.py", (), "websocket frames"),
    ("wristlinkd/adapters/status_http.py", (), "status and dashboard"),
)
#: For stacks with no wristlinkd frame of a stage.
LIBRARY_RULES: tuple[Rule, ...] = (
    ("selectors.py", ("EpollSelector.select",), EPOLL),
    ("websockets/", (), "websocket frames"),
    ("asyncio/", (), "event loop (asyncio)"),
)


def _frame_stage(frame: str, rules: tuple[Rule, ...]) -> str | None:
    name, _, where = frame.rpartition(" (")
    path = where.rsplit(":", 1)[0]
    for part, functions, stage in rules:
        if part in path and (not functions or name.startswith(functions)):
            return stage
    return None


def classify(stack: str) -> str:
    """Return the stage of one py-spy stack (frames root first, ``;``-joined)."""
    frames = stack.split(";")[::-1]
    for rules in (RULES, LIBRARY_RULES):
        for frame in frames:
            stage = _frame_stage(frame, rules)
            if stage is not None:
                return stage
    return "other"


def breakdown(lines: Iterable[str], cpu_us_per_sample: float) -> dict[str, object]:
    """Spread ``cpu_us_per_sample`` over the stages of py-spy ``raw`` lines.

    Args:
        lines: ``STACK COUNT`` lines (py-spy ``--format raw``).
        cpu_us_per_sample: the measured daemon CPU per sample to spread.

    Returns:
        ``{"stages_us_per_sample": {stage: us}, "profile_samples": N,
        "epoll_share": fraction of samples left out}``; stages in
        :data:`STAGES` order, those with no samples omitted.
    """
    counts: Counter[str] = Counter()
    for line in lines:
        stack, _, n = line.rstrip("\n").rpartition(" ")
        if stack and n.isdigit():
            counts[classify(stack)] += int(n)
    total = sum(counts.values())
    busy = total - counts[EPOLL]
    per: Mapping[str, float] = {
        stage: round(cpu_us_per_sample * counts[stage] / busy, 1) if busy else 0.0
        for stage in STAGES
        if counts[stage]
    }
    return {
        "stages_us_per_sample": dict(per),
        "profile_samples": total,
        "epoll_share": round(counts[EPOLL] / total, 3) if total else 0.0,
    }
