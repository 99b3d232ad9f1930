"""A scripted vehicle around VehicleOperations: literal times, no sockets, no tasks.

:class:`Rig` plays the autopilot and the backend at once: it answers the
operations' commands the way ArduCopter and PX4 do (a mode switch shows in
the next heartbeat, arming arms, a take-off climbs at 1 m/s, a landing
descends and disarms), sends heartbeats and telemetry every 0.25 s and
streams setpoints at 20 Hz when asked. Tests make it refuse, ignore or go
silent, and read what the operations reported.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from wristlinkd.core.events import VehicleEvent
from wristlinkd.operations.commands import LinkCommand
from wristlinkd.operations.intents import (
    CancelCommand,
    Intent,
    Note,
    Report,
    SendCommand,
)
from wristlinkd.operations.machine import OperationsConfig, VehicleOperations
from wristlinkd.operations.messages import (
    EkfStatus,
    ExtendedSysState,
    GlobalPosition,
    Heartbeat,
    LocalPosition,
    PositionTarget,
    StatusText,
    SysStatus,
    VehicleMessage,
)
from wristlinkd.operations.modes import (
    COPTER_ALT_HOLD,
    COPTER_FLIP,
    COPTER_GUIDED,
    COPTER_LAND,
    PX4_AUTO_LAND,
    PX4_AUTO_LOITER,
    PX4_AUTO_TAKEOFF,
    PX4_OFFBOARD,
    Autopilot,
    px4_custom_mode,
)

VEHICLE = (1, 1)
PX4_POSCTL = px4_custom_mode(3)
COPTER_STABILIZE = 0
HOME_AMSL_M = 100.0
STEP_S = 0.05
TELEMETRY_EVERY = 5  # steps: 4 Hz heartbeat and telemetry


@dataclass
class Rig:
    """The operations, and a vehicle that answers them."""

    autopilot: Autopilot
    config: dict[str, object] = field(default_factory=dict)
    #: Commands (by name) the vehicle refuses, with the backend's words.
    refuse: dict[str, str] = field(default_factory=dict)
    #: Commands (by name) the vehicle accepts but does not carry out.
    ignore: set[str] = field(default_factory=set)
    #: Commands (by name) never answered (the backend gives up after 3 s).
    unanswered: set[str] = field(default_factory=set)

    def __post_init__(self) -> None:
        self.ops = VehicleOperations(OperationsConfig(self.autopilot, **self.config))  # type: ignore[arg-type]
        self.px4 = self.autopilot is Autopilot.PX4
        self.now = 0.0
        self.out: list[Intent] = []
        self.pending: dict[int, tuple[SendCommand, float]] = {}
        self.sent: list[str] = []
        self.mode = PX4_POSCTL if self.px4 else COPTER_STABILIZE
        self.armed = False
        self.height_m = 0.0
        self.climb_to_m: float | None = None
        self.streaming = False
        self.silent = False
        self.follows_setpoints = True
        self._step = 0
        self.flip_ends_in: int | None = None
        self.flip_ends_as = COPTER_ALT_HOLD.custom_mode
        #: PX4's mode once its take-off is over (AUTO.LOITER by itself).
        self.takeoff_ends_as = PX4_AUTO_LOITER.custom_mode
        self._flip_steps = 0

    # -- what the operations did -------------------------------------------------

    @property
    def events(self) -> list[VehicleEvent]:
        """Return every event reported, in order."""
        return [i.event for i in self.out if isinstance(i, Report)]

    @property
    def notes(self) -> list[str]:
        """Return every log line, in order."""
        return [i.text for i in self.out if isinstance(i, Note)]

    def take(self, intents: Sequence[Intent]) -> None:
        """Record intents and carry out the command requests."""
        for intent in intents:
            self.out.append(intent)
            if isinstance(intent, SendCommand):
                self.pending[intent.key] = (intent, self.now)
                self.sent.append(intent.name)
            elif isinstance(intent, CancelCommand):
                self.pending.pop(intent.key, None)

    # -- inputs ------------------------------------------------------------------

    def frame(
        self, msg: VehicleMessage | None, source: tuple[int, int] = VEHICLE
    ) -> None:
        """Deliver one frame from the vehicle, then let the steps look."""
        self.take(self.ops.receive(source, msg, False, self.now))
        self.take(self.ops.settle(self.now))

    def request(self, command: LinkCommand) -> None:
        """The daemon asks for ``command``."""
        self.take(self.ops.request(command, self.now))

    def connect(self) -> None:
        """The vehicle's first heartbeat and telemetry; the link comes up."""
        self.telemetry()
        self.run(0.5)

    def heartbeat(self) -> Heartbeat:
        return Heartbeat(12 if self.px4 else 3, 2, self.mode, self.armed, 4)

    def telemetry(self) -> None:
        """One round of the vehicle's messages."""
        self.frame(self.heartbeat())
        if self.px4:
            self.frame(SysStatus(0x10000000, 80))
        else:
            self.frame(EkfStatus(0x33F))
        h = self.height_m
        vz = -1.0 if self.climb_to_m is not None else 0.0
        self.frame(GlobalPosition(round((HOME_AMSL_M + h) * 1000), round(h * 1000)))
        self.frame(LocalPosition(0.0, 0.0, -h, 0.0, 0.0, vz))
        self.frame(ExtendedSysState(2 if h > 0.2 else 1))

    def run(self, seconds: float) -> None:
        """Let ``seconds`` pass in 50 ms steps: vehicle, backend, deadlines."""
        end = self.now + seconds - 1e-9
        while self.now < end:
            self.now = round(self.now + STEP_S, 6)
            self._step += 1
            self._answer()
            self._fly()
            if self.streaming:
                self.take(self.ops.setpoint_sent(self.now, 0.0, 0.0, 0.0))
            if not self.silent and self._step % TELEMETRY_EVERY == 0:
                self.telemetry()
                if self.streaming and self.ops.target is not None:
                    vx = 0.0 if self.follows_setpoints else 2.0
                    self.frame(PositionTarget(1, 0xDC7, vx, 0.0, 0.0))
            due = self.ops.next_deadline()
            if due is not None and due <= self.now:
                self.take(self.ops.tick(self.now))

    def run_until_idle(self, limit_s: float = 120.0) -> None:
        """Run until no operation is under way (at most ``limit_s``)."""
        end = self.now + limit_s
        while self.ops.busy and self.now < end:
            self.run(STEP_S)

    # -- the vehicle ---------------------------------------------------------------

    def _answer(self) -> None:
        for key, (cmd, sent_s) in list(self.pending.items()):
            if self.silent or cmd.name in self.unanswered:
                if self.now - sent_s >= 3.0:
                    del self.pending[key]
                    words = f"{cmd.name}: no COMMAND_ACK after 3 attempts"
                    self.take(self.ops.command_done(key, words, self.now))
                continue
            if self.now - sent_s < 0.1:
                continue  # the round trip
            del self.pending[key]
            if cmd.name in self.refuse:
                self.frame(StatusText(3, f"{cmd.name} refused here"))
                error = self.refuse[cmd.name] + self.ops.said_since(sent_s)
                self.take(self.ops.command_done(key, error, self.now))
                continue
            if cmd.name not in self.ignore:
                self._obey(cmd)
            self.take(self.ops.command_done(key, None, self.now))

    def _obey(self, cmd: SendCommand) -> None:
        p = cmd.params
        if cmd.command == 176:
            if self.px4:
                self.mode = px4_custom_mode(int(p[1]), int(p[2]))
            else:
                self.mode = int(p[1])
            if self.mode == COPTER_FLIP.custom_mode and not self.px4:
                self._flip_steps = 0
        elif cmd.command == 400:
            self.armed = True
        elif cmd.command == 22:
            if self.px4:
                self.climb_to_m = p[6] - HOME_AMSL_M if math.isfinite(p[6]) else 2.5
                self.mode = PX4_AUTO_TAKEOFF.custom_mode
            else:
                self.climb_to_m = p[6]

    def _fly(self) -> None:
        if self.climb_to_m is not None:
            self.height_m = min(self.climb_to_m, self.height_m + STEP_S)
            if self.height_m >= self.climb_to_m:
                self.climb_to_m = None
                if self.px4 and self.mode == PX4_AUTO_TAKEOFF.custom_mode:
                    self.mode = self.takeoff_ends_as
        landing = (PX4_AUTO_LAND if self.px4 else COPTER_LAND).custom_mode
        if self.mode == landing and self.armed:
            self.height_m = max(0.0, self.height_m - STEP_S)
            if self.height_m == 0.0:
                self.armed = False
        if not self.px4 and self.mode == COPTER_FLIP.custom_mode:
            self._flip_steps += 1
            if self.flip_ends_in is not None and self._flip_steps >= self.flip_ends_in:
                self.mode = self.flip_ends_as

    # -- set-ups -------------------------------------------------------------------

    def flying(self, height_m: float = 8.0) -> None:
        """Start in the air, armed, under guided control, streaming."""
        self.armed = True
        self.height_m = height_m
        self.mode = (PX4_OFFBOARD if self.px4 else COPTER_GUIDED).custom_mode
        self.streaming = True
        self.connect()
