"""The daemon's exact latency records and the bench's reading of them."""

from __future__ import annotations

import math

import pytest

from wristlinkd.daemon.latency import LatencyRing, LatencyTrace
from wristlinkd.scenario.latency import LatencyRecords, exact_quantile, match_acks


def test_the_ring_keeps_the_newest_and_counts_what_was_overwritten() -> None:
    """A reader behind the ring gets what is left and how many it lost."""
    ring = LatencyRing(3)
    for k in range(5):
        ring.add(float(k), float(k) + 0.5)
    page = ring.since(0)
    assert page == {
        "next": 5,
        "lost": 2,
        "start_s": [2.0, 3.0, 4.0],
        "end_s": [2.5, 3.5, 4.5],
    }
    assert ring.since(4) == {"next": 5, "lost": 0, "start_s": [4.0], "end_s": [4.5]}
    assert ring.since(5)["start_s"] == []
    with pytest.raises(ValueError, match="capacity"):
        LatencyRing(0)


def test_every_sample_a_setpoint_reflects_gets_its_own_record() -> None:
    """Two samples in one tick: two records with the same written time."""
    trace = LatencyTrace(sample_capacity=8, ack_capacity=2)
    trace.setpoint_written(10.02, [10.0, 10.01])
    trace.setpoint_written(10.04, [])
    trace.ack(10.0, 10.001)
    records = LatencyRecords()
    records.add(trace.since(0, 0))
    assert records.samples == [(10.0, 10.02), (10.01, 10.02)]
    assert records.setpoint_latencies_ms() == pytest.approx([20.0, 10.0])
    assert records.acks == [(10.0, 10.001)]
    assert records.query() == "/latency?samples=2&acks=1"


def test_exact_quantiles_are_order_statistics() -> None:
    """p50 and p99 of 1..100 ms are the sample's own, not a bucket's guess."""
    values = [float(v) for v in range(1, 101)]
    assert exact_quantile(values, 0.5) == pytest.approx(50.5)
    assert exact_quantile(values, 0.99) == pytest.approx(99.01)
    assert exact_quantile(values, 1.0) == 100.0
    assert math.isnan(exact_quantile([], 0.99))


def test_each_ack_takes_the_first_later_arrival_at_the_watch() -> None:
    """Acks pair in order with watch arrivals after their hand-off; lost ones drop."""
    acks = [(1.0, 1.001), (2.0, 2.002), (3.0, 3.001)]
    received = [0.5, 1.004, 2.0015, 2.006]  # 0.5: before; 2.0015: before hand-off
    assert match_acks(acks, received) == pytest.approx([4.0, 6.0])
