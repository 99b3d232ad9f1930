"""What each watch actually streams, and what its person must change.

A person's first connection should be visible (who joined, by which app, at
what rate, with which sensors), and a stream that cannot work should say
why, naming the setting to change, instead of failing silently. The
:class:`StreamMonitor` watches every admitted peer's samples and turns them
into :class:`StreamNotice` lines (the daemon logs them at INFO or WARNING)
and a :class:`StreamReport` per peer (``/status``, the dashboard's links
panel):

* **rate**: samples per second of the watch's own clock, measured over
  ``window_s`` of watch time. Below ``min_rate_hz`` (watch-protocol.md
  section 1: watches stream at 25-200 Hz) the recogniser interpolates most
  of every gesture and each sample comes a large part of the watch timeout
  after the last: a WARNING with the app's own fix (:class:`AppProfile`).
* **sensors**: the fields present in most samples of the window (``acc``,
  ``gyro``, ``lin``, ``quat``, ``mag``). Without ``gyro`` the default
  recogniser cannot see a gesture (watch-protocol.md 4.2): a WARNING when
  the recogniser needs it.
* **batching**: the median gap between arrivals (the daemon's clock). Past
  ``max_gap_s`` (half the watch timeout by default) the vehicle holds
  between two batches whenever the network jitters: a WARNING with the
  app's fix for its batch period.

A report of the first window is one INFO line. A warning is logged once
while it holds; its clearing is one INFO line. Adapters add their own
findings as :class:`~wristlinkd.core.inbox.AppNotice` (a missing sensor, a
unit convention, a sender not allowed); the monitor keeps the latest of
everything for the status page. Nothing here reads a clock: the events
carry ``now``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from statistics import median

from wristlinkd.core.errors import UsageError
from wristlinkd.core.inbox import (
    AppProfile,
    PeerJoined,
    PeerLeft,
    SamplesReceived,
    WatchControl,
)
from wristlinkd.core.protocol import Role
from wristlinkd.core.signals import ImuSample

__all__ = ["StreamMonitor", "StreamNotice", "StreamReport", "StreamSettings"]

#: The optional sample fields, in the order reports list them.
_FIELDS = ("gyro", "lin", "quat", "mag")
#: A watch-time step longer than this restarts the measurement (a gap or a
#: new recording), so a pause is not read as a slow rate.
_RESTART_GAP_MS = 1000.0
#: Arrival gaps remembered for the batching check.
_ARRIVALS = 21


@dataclass(frozen=True, slots=True)
class StreamSettings:
    """Thresholds of :class:`StreamMonitor`.

    Attributes:
        min_rate_hz: a slower stream is reported.
        window_s: watch time per rate measurement.
        max_gap_s: a median arrival gap above this is reported (batching).
        needs_gyro: whether the configured recogniser needs ``gyro``.
        max_notices: notices kept for the status page.
    """

    min_rate_hz: float = 25.0
    window_s: float = 2.0
    max_gap_s: float = 0.15
    needs_gyro: bool = True
    max_notices: int = 40

    def __post_init__(self) -> None:
        for name in ("min_rate_hz", "window_s", "max_gap_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise UsageError(f"{name} must be finite and > 0")
        if self.max_notices < 1:
            raise UsageError("max_notices must be at least 1")


@dataclass(frozen=True, slots=True)
class StreamNotice:
    """One line about a watch's stream, for the log and the status page.

    Attributes:
        peer: the peer id.
        watch_id: the watch's name.
        code: a short stable name (``stream``, ``too_slow``, ``no_gyro``,
            ``batching``, ``rate_ok``, or an adapter's code).
        text: the line, naming what to change.
        warning: logged at WARNING (act on it) rather than INFO.
        at_s: monotonic time.
    """

    peer: str
    watch_id: str
    code: str
    text: str
    warning: bool
    at_s: float


@dataclass(frozen=True, slots=True)
class StreamReport:
    """What one connected watch streams, as last measured.

    Attributes:
        peer: the peer id.
        watch_id: the watch's name.
        via: the app's name, or the transport.
        role: ``pilot`` or ``observer``.
        rate_hz: samples per second of watch time (None until measured).
        sensors: the fields most samples carry (``acc`` first).
        arrival_gap_s: the median gap between arrivals (None until measured).
        warnings: the warnings that currently hold, one line each.
    """

    peer: str
    watch_id: str
    via: str
    role: str
    rate_hz: float | None
    sensors: tuple[str, ...]
    arrival_gap_s: float | None
    warnings: tuple[str, ...]


@dataclass(slots=True)
class _Stream:
    peer: str
    watch_id: str
    via: str
    role: Role
    app: AppProfile | None
    window_start_ms: float | None = None
    last_ms: float | None = None
    count: int = 0
    present: dict[str, int] = field(default_factory=lambda: dict.fromkeys(_FIELDS, 0))
    rate_hz: float | None = None
    sensors: tuple[str, ...] = ()
    arrivals: deque[float] = field(default_factory=lambda: deque(maxlen=_ARRIVALS))
    gap_s: float | None = None
    reported: bool = False
    warnings: dict[str, str] = field(default_factory=dict)


class StreamMonitor:
    """Measures each peer's stream and says what to change (module docstring)."""

    def __init__(self, settings: StreamSettings | None = None) -> None:
        self.settings = settings or StreamSettings()
        self._streams: dict[str, _Stream] = {}
        self._recent: deque[StreamNotice] = deque(maxlen=self.settings.max_notices)

    # -- inputs ----------------------------------------------------------------

    def control(self, event: WatchControl) -> list[StreamNotice]:
        """Take a join, a departure or an adapter's notice; return lines to log."""
        if isinstance(event, PeerJoined):
            via = event.app.name if event.app is not None else event.transport
            self._streams[event.peer] = _Stream(
                event.peer, event.watch_id, via, event.role, event.app
            )
            return []
        if isinstance(event, PeerLeft):
            self._streams.pop(event.peer, None)
            return []
        stream = self._streams.get(event.peer)
        if stream is not None and event.warning:
            if stream.warnings.get(event.code) == event.text:
                return []  # already said while it holds
            stream.warnings[event.code] = event.text
        notice = StreamNotice(
            event.peer, event.watch_id, event.code, event.text, event.warning, event.now
        )
        self._recent.append(notice)
        return [notice]

    def samples(self, batch: SamplesReceived) -> list[StreamNotice]:
        """Take a batch of a peer's samples; return lines to log (usually none)."""
        stream = self._streams.get(batch.peer)
        if stream is None:
            return []
        stream.arrivals.append(batch.now)
        out: list[StreamNotice] = []
        for sample in batch.samples:
            out += self._one(stream, sample, batch.now)
        return out

    # -- views -----------------------------------------------------------------

    def reports(self) -> tuple[StreamReport, ...]:
        """Return what every connected peer streams."""
        return tuple(
            StreamReport(
                s.peer,
                s.watch_id,
                s.via,
                s.role.name.lower(),
                s.rate_hz,
                s.sensors,
                s.gap_s,
                tuple(s.warnings.values()),
            )
            for s in self._streams.values()
        )

    def recent(self) -> tuple[StreamNotice, ...]:
        """Return the latest notices, oldest first."""
        return tuple(self._recent)

    # -- internals -------------------------------------------------------------

    def _one(self, s: _Stream, sample: ImuSample, now: float) -> list[StreamNotice]:
        t = sample.watch_time_ms
        if s.last_ms is None or not 0.0 < t - s.last_ms <= _RESTART_GAP_MS:
            self._restart(s, t)
        s.last_ms = t
        self._count(s, sample)
        assert s.window_start_ms is not None
        span_ms = t - s.window_start_ms
        if span_ms < 1000.0 * self.settings.window_s:
            return []
        s.rate_hz = (s.count - 1) / (span_ms / 1000.0)
        s.sensors = ("acc", *(f for f in _FIELDS if 2 * s.present[f] > s.count))
        gaps = [b - a for a, b in zip(s.arrivals, list(s.arrivals)[1:], strict=False)]
        s.gap_s = median(gaps) if gaps else None
        self._restart(s, t)
        self._count(s, sample)  # it also opens the next window
        return self._judge(s, now)

    @staticmethod
    def _count(s: _Stream, sample: ImuSample) -> None:
        s.count += 1
        present = s.present
        present["gyro"] += sample.gyro_rad_s is not None
        present["lin"] += sample.lin_m_s2 is not None
        present["quat"] += sample.quat_wxyz is not None
        present["mag"] += sample.mag_ut is not None

    @staticmethod
    def _restart(s: _Stream, t_ms: float) -> None:
        s.window_start_ms = t_ms
        s.count = 0
        for name in _FIELDS:
            s.present[name] = 0

    def _judge(self, s: _Stream, now: float) -> list[StreamNotice]:
        cfg = self.settings
        rate = s.rate_hz
        assert rate is not None
        out: list[StreamNotice] = []
        if not s.reported:
            s.reported = True
            out.append(
                self._notice(
                    s,
                    "stream",
                    f"{s.watch_id} ({s.peer}) via {s.via} as "
                    f"{s.role.name.lower()}: {rate:.1f} samples/s, "
                    f"sensors {' '.join(s.sensors)}",
                    now,
                    warning=False,
                )
            )
        fix = s.app
        slow = rate < cfg.min_rate_hz
        if slow:
            out += self._warn(
                s,
                "too_slow",
                f"{s.via} sends {rate:.1f} samples/s, under the "
                f"{cfg.min_rate_hz:g} the recogniser and the watch timeout are "
                "made for: "
                + (fix.rate_fix if fix else "raise the watch's sample rate"),
                now,
            )
        elif "too_slow" in s.warnings:
            del s.warnings["too_slow"]
            out.append(
                self._notice(
                    s, "rate_ok", f"{s.via} now sends {rate:.1f} samples/s", now
                )
            )
        if cfg.needs_gyro and "gyro" not in s.sensors:
            out += self._warn(
                s,
                "no_gyro",
                f"{s.via} sends no gyroscope readings: the recogniser needs them "
                "and sees no gesture: "
                + (fix.sensor_fix if fix else "send gyro with every sample"),
                now,
            )
        else:
            s.warnings.pop("no_gyro", None)
        if not slow and s.gap_s is not None and s.gap_s > cfg.max_gap_s:
            period = fix.period_fix if fix and fix.period_fix else "send more often"
            out += self._warn(
                s,
                "batching",
                f"{s.via}'s messages arrive {s.gap_s:.2f} s apart; the vehicle "
                f"holds whenever one is late: {period}",
                now,
            )
        else:
            s.warnings.pop("batching", None)
        return out

    def _warn(self, s: _Stream, code: str, text: str, now: float) -> list[StreamNotice]:
        if code in s.warnings:
            s.warnings[code] = text  # the figures change; say it once
            return []
        s.warnings[code] = text
        return [self._notice(s, code, text, now, warning=True)]

    def _notice(
        self, s: _Stream, code: str, text: str, now: float, warning: bool = False
    ) -> StreamNotice:
        notice = StreamNotice(s.peer, s.watch_id, code, text, warning, now)
        self._recent.append(notice)
        return notice
