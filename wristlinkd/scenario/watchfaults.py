"""Watch-link faults during teleoperation, measured from the daemon's flight log.

One :func:`watch_fault` run: bring the vehicle to Teleoperated, tilt the
forearm forward and keep it there (so every teleoperation setpoint is
non-zero), turn the faults on for ``degrade_s``, then lose the watch (its
samples stop with the socket open, or the connection drops), keep the arm
where it was for a while, and come back. From the .tlog:

* ``hold_s``: from the last IMU message the proxy delivered to the first
  zero setpoint that left the daemon (goal: ``watch_timeout_s`` + one
  setpoint period);
* ``stale``: non-zero setpoints after that first zero, while the pilot has
  not re-engaged (must be 0: the hold latches in Hovering);
* ``spurious_holds``: zero setpoints while the degraded link still delivered
  samples (how much the fault alone cost the pilot).

A watch clock jump is a fault of the watch, not the link: ``clock_jump_ms``
shifts every ``t_ms`` from the middle of the degraded period on.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from wristlinkd.core.signals import ImuSample
from wristlinkd.scenario.flightlog import SentSetpoint, read_setpoints
from wristlinkd.scenario.flights import to_teleoperation
from wristlinkd.scenario.netfaults import LinkFaults, UdpFaultProxy, WsFaultProxy
from wristlinkd.scenario.pilot import ScriptedPilot
from wristlinkd.scenario.rig import Rig

__all__ = ["WatchFaultPlan", "WatchFaultResult", "watch_fault"]

Proxy = UdpFaultProxy | WsFaultProxy
#: The tlog writer flushes at least once a second.
_FLUSH_S = 1.2


@dataclass(frozen=True, slots=True)
class WatchFaultPlan:
    """One scenario.

    Attributes:
        name: for tables and messages.
        faults: applied to the link during the degraded period.
        degrade_s: how long the pilot flies on the degraded link.
        loss: ``"stop"``: samples stop, the socket stays open; ``"disconnect"``:
            the connection drops too (WebSocket only).
        lost_s: how long the watch stays away.
        tilt_rad: the forward tilt held throughout (non-zero setpoints).
        clock_jump_ms: added to every ``t_ms`` from mid-degradation on.
    """

    name: str
    faults: Callable[[LinkFaults], None] = lambda f: None
    degrade_s: float = 2.0
    loss: Literal["stop", "disconnect"] = "stop"
    lost_s: float = 1.0
    tilt_rad: float = 0.35
    clock_jump_ms: float = 0.0


@dataclass
class WatchFaultResult:
    """What one scenario measured (times in seconds)."""

    name: str
    hold_s: float | None
    stale: int
    spurious_holds: int
    degraded_setpoints: int
    rejected: dict[str, int] = field(default_factory=dict)
    recovered_state: str = ""
    forwarded: int = 0
    dropped: int = 0


def _shift(samples: list[ImuSample], ms: float) -> list[ImuSample]:
    return [dataclasses.replace(s, watch_time_ms=s.watch_time_ms + ms) for s in samples]


def _rejections(status: dict[str, object]) -> dict[str, int]:
    watch = status.get("watch")
    out: dict[str, int] = {}
    if isinstance(watch, dict):
        for key, n in dict(watch.get("rejected") or {}).items():
            out[str(key)] = int(n)
    return out


async def watch_fault(
    rig: Rig, pilot: ScriptedPilot, proxy: Proxy, plan: WatchFaultPlan
) -> WatchFaultResult:
    """Fly one scenario through ``proxy`` (see the module); return its figures.

    Raises:
        PilotError: the vehicle could not be brought to Teleoperated.
    """
    await to_teleoperation(pilot, rig.status)
    before = _rejections(await rig.status())
    forwarded0, dropped0 = proxy.counters.forwarded, proxy.counters.dropped
    rate = pilot.motion.rate_hz
    ramp_s = 0.6
    hold_s = 0.5 + plan.degrade_s + plan.lost_s + 0.5
    samples = pilot.motion.tilt(
        roll_rad=plan.tilt_rad, ramp_s=ramp_s, hold_s=hold_s, back=True
    )
    n_ramp = round((ramp_s + 0.5) * rate)
    n_degrade = round(plan.degrade_s * rate)
    n_lost = round(plan.lost_s * rate)
    i0, i1, i2 = n_ramp, n_ramp + n_degrade, n_ramp + n_degrade + n_lost
    if plan.clock_jump_ms:
        mid = i0 + n_degrade // 2
        samples = samples[:mid] + _shift(samples[mid:], plan.clock_jump_ms)
        pilot.motion.t_ms += plan.clock_jump_ms
    await pilot.send(samples[:i0])
    plan.faults(proxy.faults)
    degraded_from = time.time()
    await pilot.send(samples[i0:i1])
    proxy.faults.clear()
    proxy.faults.cut = True
    lost_at = time.time()
    if plan.loss == "disconnect" and isinstance(proxy, WsFaultProxy):
        proxy.disconnect()
    await pilot.send(samples[i1:i2])
    # Delayed messages still in flight when the link went are good samples too.
    last_good = proxy.last_imu_wall_s or lost_at
    proxy.faults.cut = False
    await pilot.send(samples[i2:])
    await pilot.still(_FLUSH_S)
    status = await rig.status()
    setpoints = read_setpoints(rig.tlog_directory)
    # The degraded period, once the tilt is established, up to the loss.
    degraded = [s for s in setpoints if degraded_from + 0.1 <= s.wall_s < lost_at]
    hold, stale = _hold(setpoints, last_good)
    after = _rejections(status)
    return WatchFaultResult(
        name=plan.name,
        hold_s=hold,
        stale=stale,
        spurious_holds=sum(1 for s in degraded if s.is_zero),
        degraded_setpoints=len(degraded),
        rejected={
            k: n - before.get(k, 0) for k, n in after.items() if n > before.get(k, 0)
        },
        recovered_state=str(status["state"]),
        forwarded=proxy.counters.forwarded - forwarded0,
        dropped=proxy.counters.dropped - dropped0,
    )


def _hold(setpoints: list[SentSetpoint], last_good: float) -> tuple[float | None, int]:
    after = [s for s in setpoints if s.wall_s >= last_good]
    first = next((i for i, s in enumerate(after) if s.is_zero), None)
    if first is None:
        return None, 0
    return after[first].wall_s - last_good, sum(
        1 for s in after[first:] if not s.is_zero
    )
