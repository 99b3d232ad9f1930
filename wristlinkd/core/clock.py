"""The one clock type: a function returning monotonic seconds.

Everything that needs the time takes a :data:`Clock` (the event loop's
``loop.time`` in the daemon, a test's literal times in unit tests); nothing
in the core reads the time itself.
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["Clock"]

#: Monotonic seconds (the epoch is the caller's: ``loop.time``, ``time.monotonic``).
Clock = Callable[[], float]
