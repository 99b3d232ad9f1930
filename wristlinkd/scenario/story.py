"""The paper's whole story, flown by a scripted pilot, every step checked.

Up -> take off and hover; Circle -> teleoperation; tilt forward, tilt left,
turn; Up -> fly up until the altitude cue rises near hM (the height staying
below hM); Down -> back to teleoperation; a flip (ArduPilot; PX4 refuses it
with a reason); Circle -> hover; Down -> land. Each step says what it
expects of the vehicle and checks it against the daemon's own status
(vehicle telemetry), so a step "passes" only if the vehicle really did it.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

from wristlinkd.core.control import ENVELOPE_MARGIN_M
from wristlinkd.core.protocol import Haptic
from wristlinkd.scenario.pilot import PilotError, ScriptedPilot

__all__ = ["Sample", "StepResult", "Story", "StoryResult"]

StatusFn = Callable[[], Awaitable[dict[str, Any]]]


@dataclass(frozen=True, slots=True)
class Sample:
    """One point of the flight, from the daemon's status."""

    t_s: float
    state: str
    north_m: float
    east_m: float
    height_m: float
    yaw_rad: float
    haptic_level: float
    haptic_kind: str


@dataclass(frozen=True, slots=True)
class StepResult:
    """What one step did."""

    t_s: float
    name: str
    ok: bool
    detail: str
    gesture: str = ""
    score: float | None = None
    state: str = ""


@dataclass
class StoryResult:
    """The whole flight."""

    steps: list[StepResult] = field(default_factory=list)
    track: list[Sample] = field(default_factory=list)
    gestures: list[tuple[float, str]] = field(default_factory=list)
    #: The watch's haptic messages, on the story's clock (as ``track``).
    haptics: list[tuple[float, Haptic]] = field(default_factory=list)
    min_height_m: float = 0.0
    max_height_m: float = 0.0
    completed: bool = False

    @property
    def ok(self) -> bool:
        """Return whether the story ran to its end and every step happened."""
        return self.completed and bool(self.steps) and all(s.ok for s in self.steps)


class _Failed(Exception):
    pass


class Story:
    """Fly the story with ``pilot``; read the vehicle through ``status``."""

    def __init__(
        self,
        pilot: ScriptedPilot,
        status: StatusFn,
        *,
        autopilot: str,
        takeoff_height_m: float,
        max_height_m: float,
        min_height_m: float,
        flips: bool,
        on_step: Callable[[StepResult, Sample | None], None] | None = None,
        ready_timeout_s: float = 90.0,
        envelope_allowance_m: float = 0.0,
    ) -> None:
        self.pilot = pilot
        self.status = status
        self.autopilot = autopilot
        self.takeoff_height_m = takeoff_height_m
        self.max_height_m = max_height_m
        self.min_height_m = min_height_m
        self.flips = flips
        self.on_step = on_step
        self.ready_timeout_s = ready_timeout_s
        #: How far above hM the height may peak (a simulator sped up runs the
        #: daemon's control loop relatively slower).
        self.envelope_allowance_m = envelope_allowance_m
        self.result = StoryResult(min_height_m=min_height_m, max_height_m=max_height_m)
        self._t0 = time.monotonic()
        self._last: dict[str, Any] = {}
        self.poll_errors = 0
        self.last_poll_error = ""

    # -- plumbing ---------------------------------------------------------------

    def _now(self) -> float:
        return time.monotonic() - self._t0

    async def _poll(self) -> None:
        while True:
            try:
                s = await self.status()
            except Exception as e:  # keep polling; a stale view must not go unseen
                self.poll_errors += 1
                self.last_poll_error = repr(e)
                await asyncio.sleep(0.1)
                continue
            self._last = s
            v = s.get("vehicle", {})
            pos = v.get("position_ned_m") or (0.0, 0.0, 0.0)
            self.result.track.append(
                Sample(
                    self._now(),
                    s.get("state", ""),
                    float(pos[0]),
                    float(pos[1]),
                    float(v.get("height_m") or 0.0),
                    float(v.get("yaw_rad") or 0.0),
                    float(s.get("haptic", {}).get("level", 0.0)),
                    str(s.get("haptic", {}).get("kind", "")),
                )
            )
            await asyncio.sleep(0.1)

    def _vehicle(self) -> dict[str, Any]:
        vehicle: dict[str, Any] = self._last.get("vehicle", {})
        return vehicle

    def _height(self) -> float:
        return float(self._vehicle().get("height_m") or 0.0)

    def _position(self) -> tuple[float, float]:
        pos = self._vehicle().get("position_ned_m") or (0.0, 0.0, 0.0)
        return float(pos[0]), float(pos[1])

    def _peak_since(self, t_s: float) -> float:
        return max(
            (x.height_m for x in self.result.track if x.t_s >= t_s),
            default=self._height(),
        )

    def _yaw(self) -> float:
        return float(self._vehicle().get("yaw_rad") or 0.0)

    def _record(self, name: str, ok: bool, detail: str, gesture: str = "") -> None:
        if self.poll_errors:
            detail += (
                f" (status read failed {self.poll_errors}x: {self.last_poll_error})"
            )
        det = self._last.get("last_detection") or {}
        step = StepResult(
            self._now(),
            name,
            ok,
            detail,
            gesture,
            det.get("score") if gesture else None,
            self._last.get("state", ""),
        )
        self.result.steps.append(step)
        if gesture:
            # When the daemon recognised it (its acknowledgement), not when
            # the step's outcome was known (a take-off takes seconds).
            acks = [at for at, h in self.pilot.haptics() if h.kind == "ack"]
            at = acks[-1] - self._t0 if acks else step.t_s
            self.result.gestures.append((at, gesture))
        if self.on_step is not None:
            self.on_step(step, self.result.track[-1] if self.result.track else None)
        if not ok:
            raise _Failed(detail)

    async def _wait(
        self, condition: Callable[[], bool], timeout_s: float, what: str
    ) -> None:
        try:
            await self.pilot.until(lambda _p: condition(), timeout_s, what)
        except PilotError as e:
            raise _Failed(str(e)) from None

    async def _gesture(self, label: str, state: str, what: str) -> int:
        try:
            return await self.pilot.command(label, lambda p: p.state == state, what)
        except PilotError as e:
            self._record(what, False, str(e), label)
            raise AssertionError("unreachable") from None

    # -- the story ----------------------------------------------------------------

    async def run(self) -> StoryResult:
        """Fly every step; stop at the first that does not happen."""
        poller = asyncio.create_task(self._poll())
        try:
            await self._steps()
            self.result.completed = True
        except _Failed as failure:
            # A wait that timed out has no step of its own yet: record it.
            if not self.result.steps or self.result.steps[-1].ok:
                with contextlib.suppress(_Failed):
                    self._record("(next step)", False, str(failure))
        finally:
            poller.cancel()
            # On the story's clock (seconds since it began), as the track.
            self.result.haptics = [(at - self._t0, h) for at, h in self.pilot.haptics()]
        return self.result

    async def _steps(self) -> None:
        p = self.pilot
        await p.still(1.0)
        await self._wait(
            lambda: bool(self._vehicle().get("ready")),
            self.ready_timeout_s,
            "the vehicle to be ready (position estimate)",
        )
        self._record("vehicle ready", True, str(self._vehicle().get("mode", "")))

        n = await self._gesture("up", "hovering", "Up -> take off")
        await self._wait(
            lambda: self.pilot.phase == "idle" and self.pilot.state == "hovering",
            60.0,
            "the take-off to complete",
        )
        h = self._height()
        # The firmware says when its take-off is over; PX4 ends it within
        # NAV_MC_ALT_RAD and hovers 0.4-1 m low (as the link accepts it).
        t = self.takeoff_height_m
        self._record(
            "Up -> take off and hover",
            bool(self._vehicle().get("airborne")) and h >= max(0.5 * t, t - 1.5),
            f"hovering at {h:.2f} m ({n} attempt(s))",
            "up",
        )

        await self._gesture("circle_cw", "teleoperated", "Circle -> teleoperation")
        self._record(
            "Circle -> teleoperation", True, "the watch pose now flies", "circle"
        )

        await self._tilt_step("tilt forward", roll_rad=0.45, forward=True)
        await self._tilt_step("tilt left", pitch_rad=0.45, forward=False)
        # Eq. 2 makes the heading follow the forearm's: turn, hold, come back.
        yaw0, t0 = self._yaw(), self._now()
        await p.tilt(yaw_rad=0.6, ramp_s=0.8, hold_s=3.0)
        await p.still(1.0)
        # NED yaw is clockwise positive: a left turn makes it decrease.
        turned = max(
            (-_wrap(x.yaw_rad - yaw0) for x in self.result.track if x.t_s >= t0),
            default=0.0,
        )
        self._record(
            "turn left", turned > 0.3, f"turned {turned:.2f} rad counter-clockwise"
        )

        await self._gesture("up", "fly_up", "Up -> fly up")
        start, climb_t0 = self._height(), self._now()
        # Fly up stops ENVELOPE_MARGIN_M below hM (control.py); the height
        # the autopilot reports stays below hM (PX4: its estimate wanders by
        # up to 0.5 m while the vehicle holds, measured in tests/firmware).
        margin = min(ENVELOPE_MARGIN_M, 0.25 * (self.max_height_m - self.min_height_m))
        ceiling = (
            self.max_height_m
            + self.envelope_allowance_m
            + (0.5 if self.autopilot == "px4" else 0.0)
        )
        top = self.max_height_m - margin - 0.3
        await self._wait(
            lambda: self._height() >= top, 40.0, f"the climb to {top:.1f} m"
        )
        await p.still(2.0)
        levels = [h.level for _, h in p.haptics() if h.kind == "altitude"]
        rising = len(levels) >= 2 and max(levels) > levels[0]
        peak = self._peak_since(climb_t0)
        self._record(
            "Up -> fly up to near hM",
            self._height() > start + 1.0
            and rising
            and max(levels, default=0) > 0.05
            and peak <= ceiling,
            f"{start:.1f} -> {self._height():.1f} m, peak {peak:.2f} m "
            f"(hM {self.max_height_m:.1f}); altitude cue up to "
            f"{max(levels, default=0.0):.2f}",
            "up",
        )

        await self._gesture("down", "teleoperated", "Down -> teleoperation")
        peak = self._peak_since(climb_t0)
        self._record(
            "Down -> back to teleoperation",
            peak <= ceiling,
            f"at {self._height():.1f} m, peak {peak:.2f} m",
            "down",
        )

        await self._flip_step()

        await self._gesture("circle_ccw", "hovering", "Circle -> hover")
        self._record(
            "Circle -> hover", True, f"holding at {self._height():.1f} m", "circle"
        )

        await self._gesture("down", "autonomous", "Down -> land")
        await self._wait(
            lambda: not self._vehicle().get("armed", True), 90.0, "landing and disarm"
        )
        self._record(
            "Down -> land",
            self._height() < 0.3,
            f"landed and disarmed at {self._height():.2f} m",
            "down",
        )

    async def _tilt_step(
        self, name: str, *, forward: bool, roll_rad: float = 0.0, pitch_rad: float = 0.0
    ) -> None:
        n0, e0 = self._position()
        yaw = self._yaw()
        await self.pilot.tilt(
            roll_rad=roll_rad, pitch_rad=pitch_rad, ramp_s=0.8, hold_s=3.0
        )
        await self.pilot.still(1.5)
        n1, e1 = self._position()
        dn, de = n1 - n0, e1 - e0
        fwd = dn * math.cos(yaw) + de * math.sin(yaw)
        right = -dn * math.sin(yaw) + de * math.cos(yaw)
        moved = fwd if forward else -right
        self._record(
            name, moved > 1.0, f"moved {fwd:+.1f} m forward, {-right:+.1f} m left"
        )

    async def _flip_step(self) -> None:
        if self.autopilot != "ardupilot" or not self.flips:
            await self.pilot.gesture("left")
            await self.pilot.still(1.5)
            refused = [s for s in self.pilot.states() if "refused" in s.message]
            self._record(
                "Left -> flip refused",
                bool(refused) and self.pilot.state == "teleoperated",
                refused[-1].message if refused else "no refusal",
                "left",
            )
            return
        await self._wait(lambda: self._height() >= 6.5, 1.0, "flip height")
        h0 = self._height()
        await self._gesture("left", "left_flip", "Left -> flip")
        await self._wait(
            lambda: self.pilot.state == "teleoperated", 15.0, "the flip to end"
        )
        done = any(s.message == "flip done" for s in self.pilot.states())
        self._record(
            "Left -> flip, then back",
            done,
            f"flipped at {h0:.1f} m, now {self._height():.1f} m",
            "left",
        )


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi
