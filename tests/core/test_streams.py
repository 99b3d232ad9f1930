"""The stream check: rate, sensors and batching of each watch, with the app's fix."""

from __future__ import annotations

import pytest

from wristlinkd.core.errors import UsageError
from wristlinkd.core.inbox import (
    AppNotice,
    AppProfile,
    PeerJoined,
    PeerLeft,
    SamplesReceived,
)
from wristlinkd.core.protocol import Role
from wristlinkd.core.signals import ImuSample
from wristlinkd.core.streams import StreamMonitor, StreamSettings

APP = AppProfile(
    "Some App",
    rate_fix="set Rate to 50 Hz",
    sensor_fix="tick Gyro",
    period_fix="push 10/s",
)


def _sample(t_ms: float, gyro: bool = True, quat: bool = False) -> ImuSample:
    return ImuSample(
        t_ms,
        (0.0, 0.0, 9.8),
        (0.0, 0.0, 0.1) if gyro else None,
        (0.0, 0.0, 0.0),
        (1.0, 0.0, 0.0, 0.0) if quat else None,
        (20.0, 0.0, -40.0),
    )


def _feed(
    monitor: StreamMonitor,
    rate_hz: float,
    seconds: float,
    *,
    peer: str = "p",
    per_batch: int = 1,
    gyro: bool = True,
    t0_ms: float = 0.0,
    now0: float = 100.0,
) -> list[str]:
    """Stream at ``rate_hz`` for ``seconds``; return the notice codes."""
    codes: list[str] = []
    step_ms = 1000.0 / rate_hz
    n = round(seconds * rate_hz)
    for i in range(0, n, per_batch):
        batch = tuple(
            _sample(t0_ms + (i + k) * step_ms, gyro=gyro) for k in range(per_batch)
        )
        now = now0 + (i + per_batch - 1) * step_ms / 1000.0
        codes += [
            x.code for x in monitor.samples(SamplesReceived(peer, "w", batch, now))
        ]
    return codes


def _join(
    monitor: StreamMonitor, app: AppProfile | None = APP, peer: str = "p"
) -> None:
    monitor.control(PeerJoined(peer, "w", "app", Role.PILOT, 100.0, app=app))


def test_a_good_stream_is_reported_once_with_its_rate_and_sensors() -> None:
    """50 Hz with gyro: one INFO line naming app, rate and sensors; no warning."""
    m = StreamMonitor()
    _join(m)
    assert _feed(m, 50.0, 5.0) == ["stream"]
    (report,) = m.reports()
    assert report.via == "Some App"
    assert report.role == "pilot"
    assert report.rate_hz == pytest.approx(50.0, rel=0.02)
    assert report.sensors == ("acc", "gyro", "lin", "mag")
    assert report.warnings == ()
    (first,) = m.recent()
    assert not first.warning
    assert "Some App" in first.text
    assert "50.0 samples/s" in first.text
    assert "acc gyro lin mag" in first.text


def test_a_slow_stream_names_the_apps_setting_once_and_its_recovery() -> None:
    """5 Hz warns with the app's own fix, once; back at 50 Hz an INFO says so."""
    m = StreamMonitor()
    _join(m)
    codes = _feed(m, 5.0, 8.0)
    assert codes == ["stream", "too_slow"]  # repeated windows stay silent
    warning = next(n for n in m.recent() if n.code == "too_slow")
    assert warning.warning
    assert "5.0 samples/s" in warning.text
    assert "set Rate to 50 Hz" in warning.text
    assert m.reports()[0].warnings[0].startswith("Some App sends 5.0 samples/s")
    assert _feed(m, 50.0, 3.0, t0_ms=8000.0, now0=108.0) == ["rate_ok"]
    assert m.reports()[0].warnings == ()


def test_no_gyroscope_warns_only_when_the_recogniser_needs_it() -> None:
    """Without gyro the spotter sees nothing: warned with the app's sensor fix."""
    m = StreamMonitor()
    _join(m)
    assert _feed(m, 50.0, 5.0, gyro=False) == ["stream", "no_gyro"]
    assert "tick Gyro" in m.reports()[0].warnings[0]
    assert _feed(m, 50.0, 3.0, t0_ms=5000.0, now0=105.0) == []  # gyro came back
    assert m.reports()[0].warnings == ()
    relaxed = StreamMonitor(StreamSettings(needs_gyro=False))
    _join(relaxed)
    assert _feed(relaxed, 50.0, 3.0, gyro=False) == ["stream"]


def test_batches_far_apart_are_reported_with_the_period_fix() -> None:
    """100 Hz in batches every 0.25 s: the vehicle would hold between them."""
    m = StreamMonitor()
    _join(m)
    assert _feed(m, 100.0, 6.0, per_batch=25) == ["stream", "batching"]
    assert "push 10/s" in m.reports()[0].warnings[0]
    assert m.reports()[0].arrival_gap_s == pytest.approx(0.25)
    assert _feed(m, 100.0, 6.0, per_batch=5, t0_ms=6000.0, now0=106.0) == []
    assert m.reports()[0].warnings == ()


def test_a_watch_without_an_app_profile_gets_generic_advice() -> None:
    """A native watch is named by its transport and told what to send."""
    m = StreamMonitor()
    _join(m, app=None)
    _feed(m, 5.0, 3.0, gyro=False)
    _feed(m, 100.0, 3.0, per_batch=30, t0_ms=3000.0, now0=103.0)
    texts = " | ".join(n.text for n in m.recent())
    assert "via app" in texts
    assert "raise the watch's sample rate" in texts
    assert "send gyro with every sample" in texts
    assert "send more often" in texts


def test_gaps_and_restarts_start_a_new_measurement() -> None:
    """A pause or a clock going back is not read as a slow rate."""
    m = StreamMonitor()
    _join(m)
    _feed(m, 50.0, 1.5)
    _feed(m, 50.0, 1.5, t0_ms=60_000.0, now0=160.0)  # a long pause
    _feed(m, 50.0, 1.5, t0_ms=10.0, now0=170.0)  # the clock went back
    assert m.reports()[0].rate_hz is None  # no window of 2 s completed
    assert _feed(m, 50.0, 3.0, t0_ms=2000.0, now0=180.0) == ["stream"]


def test_adapter_notices_are_kept_and_said_once_while_they_hold() -> None:
    """An app's notice joins the peer's warnings; repeats are not logged twice."""
    m = StreamMonitor(StreamSettings(max_notices=3))
    stranger = AppNotice("x", "", "not_allowed", "add x", 1.0)
    assert [n.code for n in m.control(stranger)] == ["not_allowed"]  # no peer yet
    _join(m)
    notice = AppNotice("p", "w", "units", "converted", 2.0, warning=False)
    assert len(m.control(notice)) == 1
    assert len(m.control(notice)) == 1  # information is not deduplicated
    warn = AppNotice("p", "w", "missing_sensor", "no game rotation", 3.0)
    assert len(m.control(warn)) == 1
    assert m.control(warn) == []
    assert m.reports()[0].warnings == ("no game rotation",)
    assert len(m.recent()) == 3  # bounded
    m.control(PeerLeft("p", "w", True, "closed", 4.0))
    assert m.reports() == ()
    assert m.samples(SamplesReceived("p", "w", (_sample(0.0),), 5.0)) == []


@pytest.mark.parametrize(
    "kwargs",
    [
        {"min_rate_hz": 0.0},
        {"window_s": float("nan")},
        {"max_gap_s": -1.0},
        {"max_notices": 0},
    ],
)
def test_bad_settings_are_refused(kwargs: dict[str, float]) -> None:
    """Thresholds must be finite and positive."""
    with pytest.raises(UsageError):
        StreamSettings(**kwargs)  # type: ignore[arg-type]
