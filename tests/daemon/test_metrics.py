"""The hot-path counters expose what prometheus_client's own classes would."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Histogram, generate_latest
from prometheus_client.parser import text_string_to_metric_families

from wristlinkd.core.effects import ZERO_SETPOINT, SetpointFlu
from wristlinkd.daemon.metrics import _LATENCY_BUCKETS_S, Metrics

FAMILIES = (
    "wristlinkd_setpoints",
    "wristlinkd_zero_setpoints",
    "wristlinkd_setpoint_latency_seconds",
    "wristlinkd_samples",
)


Sample = tuple[str, list[tuple[str, str]], float]


def _families(text: bytes) -> list[tuple[str, str, str, list[Sample]]]:
    """Return FAMILIES as prometheus_client's parser reads them (no _created).

    Each family: name, type, help and its samples (name, labels, value), sorted.
    """
    return sorted(
        (
            family.name,
            family.type,
            family.documentation,
            sorted((s.name, sorted(s.labels.items()), s.value) for s in family.samples),
        )
        for family in text_string_to_metric_families(text.decode())
        if family.name in FAMILIES
    )


def test_counters_and_histogram_match_prometheus_clients() -> None:
    """Same names, help, buckets and values as Counter and Histogram, at bounds too."""
    metrics = Metrics()
    registry = CollectorRegistry()
    setpoints = Counter("wristlinkd_setpoints", "Setpoints streamed", registry=registry)
    zeros = Counter(
        "wristlinkd_zero_setpoints",
        "Setpoints streamed that were exactly zero",
        registry=registry,
    )
    latency = Histogram(
        "wristlinkd_setpoint_latency_seconds",
        "Oldest new watch sample's arrival to the setpoint reflecting it written",
        buckets=_LATENCY_BUCKETS_S,
        registry=registry,
    )
    samples = Counter(
        "wristlinkd_samples", "Pilot samples processed", registry=registry
    )
    moving = SetpointFlu(1.0, 0.0, 0.0, 0.0)
    ages = [None, 0.0, 0.001, 0.0011, 0.02, 0.25, 1.0, 3.0, 0.0149]
    for k, age in enumerate(ages):
        setpoint = ZERO_SETPOINT if k % 3 == 0 else moving
        metrics.setpoint(setpoint, age)
        setpoints.inc()
        if setpoint.is_zero:
            zeros.inc()
        if age is not None:
            latency.observe(age)
        metrics.sample()
        samples.inc()
    text = metrics.render()
    ours = _families(text)
    assert ours == _families(generate_latest(registry))
    assert [(name, len(samples)) for name, _, _, samples in ours] == [
        ("wristlinkd_samples", 1),
        ("wristlinkd_setpoint_latency_seconds", 13 + 2),  # buckets, count, sum
        ("wristlinkd_setpoints", 1),
        ("wristlinkd_zero_setpoints", 1),
    ]
    # 0 and 0.001, written as prometheus_client writes it.
    assert b'wristlinkd_setpoint_latency_seconds_bucket{le="0.001"} 2.0\n' in text
