"""The one clock type."""

from __future__ import annotations

import time
from collections.abc import Callable

from wristlinkd.core.clock import Clock


def test_the_clock_is_a_function_returning_seconds() -> None:
    """A monotonic clock and a test's literal times are both a Clock."""
    assert Clock == Callable[[], float]
    ticks = iter([1.0, 2.5])
    clocks: list[Clock] = [time.monotonic, lambda: next(ticks)]
    assert all(isinstance(c(), float) for c in clocks)
