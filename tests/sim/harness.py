"""Drive a sans-I/O autopilot with real MAVLink bytes and literal times."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from wristlinkd.sim import (
    Autopilot,
    AutopilotSettings,
    EmulatedArduCopter,
    EmulatedAutopilot,
    make_autopilot,
    make_vehicle,
)

M = mavlink
STEP_S = 0.01


def join_statustexts(messages: list[Any]) -> list[str]:
    """Return STATUSTEXT texts with MAVLink 2 chunks (same id) joined."""
    texts: list[str] = []
    last_id = 0
    for m in messages:
        if m.id and m.id == last_id and m.chunk_seq > 0:
            texts[-1] += m.text
        else:
            texts.append(m.text)
        last_id = m.id
    return texts


GCS_SYSID = 255


@dataclass
class Rig:
    """An autopilot, its vehicle, a GCS-side codec, and everything it sent."""

    ap: EmulatedAutopilot
    t: float = 0.0
    out: list[Any] = field(default_factory=list)
    gcs: Any = None
    parser: Any = None

    @classmethod
    def make(
        cls,
        flavour: Autopilot,
        *,
        ready_delay_s: float = 1.0,
        boot_delay_s: float = 0.0,
        params: dict[str, float] | None = None,
    ) -> Rig:
        """Return a rig whose autopilot powers on at t = 0 and is booted."""
        settings = AutopilotSettings(
            flavour,
            ready_delay_s=ready_delay_s,
            boot_delay_s=boot_delay_s,
            params=params or {},
        )
        rig = cls(make_autopilot(settings, make_vehicle(flavour), 0.0))
        rig.gcs = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=190)
        rig.parser = mavlink.MAVLink(None)
        rig.run(boot_delay_s)
        return rig

    @property
    def copter(self) -> EmulatedArduCopter:
        """Return the autopilot as ArduCopter (for its own attributes)."""
        assert isinstance(self.ap, EmulatedArduCopter)
        return self.ap

    @property
    def state(self) -> Any:
        """Return the vehicle's true state."""
        return self.ap.vehicle.state

    def wire(self, msg: Any, source_system: int = GCS_SYSID) -> Any:
        """Return ``msg`` after a trip through MAVLink 2 bytes."""
        codec = self.gcs
        if source_system != GCS_SYSID:
            codec = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=190)
        (decoded,) = self.parser.parse_buffer(msg.pack(codec))
        return decoded

    def run(self, seconds: float, each: Callable[[float], None] | None = None) -> None:
        """Advance ``seconds``, calling ``each(t)`` every STEP_S first."""
        for _ in range(round(seconds / STEP_S)):
            self.t = round(self.t + STEP_S, 6)
            if each is not None:
                each(self.t)
            self.ap.advance(self.t)
            self.out += self.ap.drain()

    def run_until(
        self,
        condition: Callable[[], bool],
        limit_s: float = 60.0,
        each: Callable[[float], None] | None = None,
    ) -> float:
        """Advance until ``condition()``; return the simulated seconds it took."""
        start = self.t
        while not condition():
            if self.t - start > limit_s:
                raise AssertionError(f"not within {limit_s} s")
            self.run(STEP_S, each)
        return round(self.t - start, 6)

    def send(self, msg: Any, source_system: int = GCS_SYSID) -> None:
        """Deliver one message now."""
        self.ap.receive(self.wire(msg, source_system), self.t)
        self.out += self.ap.drain()

    def command(self, command: int, *params: float) -> int | None:
        """Send COMMAND_LONG; return the ACK's result (None: no ACK)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        before = len(self.out)
        self.send(M.MAVLink_command_long_message(1, 1, command, 0, *p))
        acks = [
            m
            for m in self.out[before:]
            if m.get_type() == "COMMAND_ACK" and m.command == command
        ]
        return acks[-1].result if acks else None

    def set_mode(self, *params: float) -> int | None:
        """MAV_CMD_DO_SET_MODE with the given params."""
        return self.command(M.MAV_CMD_DO_SET_MODE, *params)

    def arm(self, force: bool = False) -> int | None:
        """MAV_CMD_COMPONENT_ARM_DISARM(1)."""
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196 if force else 0)

    def setpoint(
        self,
        vx: float = 0.0,
        vy: float = 0.0,
        vz: float = 0.0,
        yaw_rate: float = 0.0,
        *,
        frame: int = M.MAV_FRAME_BODY_NED,
        mask: int = 1479,
        x: float = 0.0,
        y: float = 0.0,
        z: float = 0.0,
        yaw: float = 0.0,
    ) -> None:
        """Send SET_POSITION_TARGET_LOCAL_NED."""
        self.send(
            M.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, frame, mask, x, y, z, vx, vy, vz, 0, 0, 0, yaw, yaw_rate
            )
        )

    def streaming(self, *args: float, **kwargs: Any) -> Callable[[float], None]:
        """Return an ``each`` that sends a setpoint at 20 Hz."""
        last = [-math.inf]

        def each(t: float) -> None:
            if t - last[0] >= 0.05 - 1e-9:
                last[0] = t
                self.setpoint(*args, **kwargs)

        return each

    def rc(self, *channels: int, source_system: int = GCS_SYSID) -> None:
        """Send RC_CHANNELS_OVERRIDE for channels 1-8 (65535 for the rest)."""
        ch = list(channels) + [65535] * (8 - len(channels))
        self.send(M.MAVLink_rc_channels_override_message(1, 1, *ch), source_system)

    def sent(self, kind: str, since: int = 0) -> list[Any]:
        """Return the messages of one type sent since index ``since``."""
        return [m for m in self.out[since:] if m.get_type() == kind]

    def texts(self, since: int = 0) -> list[str]:
        """Return the STATUSTEXTs sent since index ``since`` (chunks joined)."""
        return join_statustexts(self.sent("STATUSTEXT", since))

    def last(self, kind: str) -> Any:
        """Return the latest message of one type."""
        found = self.sent(kind)
        assert found, f"no {kind} sent"
        return found[-1]


def arducopter_hovering(height_m: float = 5.0, **kw: Any) -> Rig:
    """Return an ArduCopter in GUIDED, armed, hovering still at ``height_m``."""
    rig = Rig.make(Autopilot.ARDUPILOT, **kw)
    rig.run(1.0)
    assert rig.set_mode(1, 4) == M.MAV_RESULT_ACCEPTED  # GUIDED
    assert rig.arm() == M.MAV_RESULT_ACCEPTED
    takeoff = rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, height_m)
    assert takeoff == M.MAV_RESULT_ACCEPTED
    rig.run_until(lambda: rig.copter.guided == "position", 30.0)
    rig.run(3.0)
    return rig


def px4_offboard_hovering(height_m: float = 4.0, **kw: Any) -> Rig:
    """Return a PX4 in OFFBOARD, armed, hovering at about ``height_m``."""
    rig = Rig.make(Autopilot.PX4, **kw)
    rig.run(1.0)
    rig.run(1.5, rig.streaming())
    assert rig.set_mode(1, 6) == M.MAV_RESULT_ACCEPTED  # OFFBOARD
    assert rig.arm() == M.MAV_RESULT_ACCEPTED
    rig.run_until(lambda: rig.state.height_m >= height_m, 30.0, rig.streaming(vz=-1.0))
    rig.run(4.0, rig.streaming())
    return rig
