"""What watches the link while no operation runs: stream, echo, watchdog, signing.

* :class:`SetpointStream` remembers what was streamed and since when (the
  >= 1 s before GUIDED / OFFBOARD, and the echo guard's reference);
* :class:`EchoGuard` compares POSITION_TARGET_LOCAL_NED with what was sent
  (ArduCopter silently holds on a setpoint it cannot use, FIRMWARE-NOTES.md);
* :class:`Watchdog` declares the link lost when nothing at all came for
  ``timeout_s`` (any frame is a sign of life; only a heartbeat restores it);
* :class:`SigningWatch` notices a vehicle that signs and signatures that fail.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from wristlinkd.operations.telemetry import PositionTargetEcho

__all__ = [
    "GUARD_PERSIST_S",
    "STREAM_GAP_S",
    "EchoGuard",
    "SetpointStream",
    "SigningWatch",
    "Watchdog",
]

#: Setpoints this old no longer count as a stream (a gap restarts the count).
STREAM_GAP_S = 0.5
#: The echo must disagree this long before the guard reports it.
GUARD_PERSIST_S = 1.0
#: How far the echo may be from a recent setpoint: fixed + proportional.
_GUARD_TOLERANCE_M_S = 0.25
_GUARD_TOLERANCE_RATIO = 0.15


class SetpointStream:
    """The setpoints sent: since when without a gap, the last few."""

    def __init__(self) -> None:
        self.first_s = -math.inf
        self.last_s = -math.inf
        #: (sent at, horizontal speed m/s, down speed m/s), NED body frame.
        self.recent: deque[tuple[float, float, float]] = deque(maxlen=16)

    def sent(self, now: float, vx: float, vy: float, vz: float) -> None:
        """Note a setpoint sent at ``now`` (body-frame NED velocities)."""
        if now - self.last_s > STREAM_GAP_S:
            self.first_s = now
        self.last_s = now
        self.recent.append((now, math.hypot(vx, vy), vz))

    def streaming(self, now: float) -> bool:
        """Return whether setpoints are flowing (the last within the gap)."""
        return now - self.last_s <= STREAM_GAP_S

    def streamed_for(self, now: float) -> float:
        """Return how long the stream has flowed without a gap (s)."""
        return now - self.first_s if self.streaming(now) else 0.0


@dataclass(frozen=True, slots=True)
class GuardVerdict:
    """What the guard found: ``ignored`` with a reason, or followed again."""

    ignored: bool
    reason: str


class EchoGuard:
    """The silent-stop guard: the echo must match a recent setpoint."""

    def __init__(self) -> None:
        self.since: float | None = None
        #: Reported as not following (until the echo agrees again).
        self.ignored = False

    def reset(self) -> None:
        """The guard does not apply now (not flying guided, no stream...)."""
        self.since = None

    def check(
        self, now: float, echo: PositionTargetEcho, stream: SetpointStream
    ) -> GuardVerdict | None:
        """Compare ``echo`` with the recent setpoints; return a change or ``None``."""
        evx, evy, evz = echo.velocity_ned_m_s
        ignores_velocity = bool(echo.type_mask & (8 | 16 | 32))
        horizontal = math.hypot(evx, evy)
        ok = False
        for sent_s, h, vz in stream.recent:
            if now - sent_s > 2 * GUARD_PERSIST_S:
                continue
            tol_h = _GUARD_TOLERANCE_M_S + _GUARD_TOLERANCE_RATIO * h
            tol_v = _GUARD_TOLERANCE_M_S + _GUARD_TOLERANCE_RATIO * abs(vz)
            moving = h > tol_h or abs(vz) > tol_v
            if ignores_velocity and moving:
                continue
            if abs(horizontal - h) <= tol_h and abs(evz - vz) <= tol_v:
                ok = True
                break
        if ok:
            self.since = None
            if self.ignored:
                self.ignored = False
                return GuardVerdict(False, "the autopilot follows the setpoints again")
            return None
        if self.since is None:
            self.since = now
        elif now - self.since >= GUARD_PERSIST_S and not self.ignored:
            self.ignored = True
            _, h, vz = stream.recent[-1]
            return GuardVerdict(
                True,
                "the autopilot is not following the velocity setpoints: its "
                f"POSITION_TARGET_LOCAL_NED says {horizontal:.2f} m/s horizontal, "
                f"{evz:.2f} m/s down (mask {echo.type_mask}) for {h:.2f} / "
                f"{vz:.2f} sent",
            )
        return None


class Watchdog:
    """Link loss when nothing at all came for ``timeout_s``.

    Any frame from the vehicle counts as a sign of life, not only its 1 Hz
    heartbeat: on real PX4 SITL under load the heartbeat came 1.3-2.2 s
    apart while ATTITUDE streamed at 20 Hz, and on a lossy radio one lost
    heartbeat makes a 2 s gap; either was a spurious "link lost" that threw
    the pilot out of Teleoperated. Only a heartbeat restores the link.
    """

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.heard_at = -math.inf
        #: When to look again (``None``: no check pending).
        self.due_s: float | None = None

    def heard(self, now: float) -> None:
        """Note a frame from the vehicle."""
        self.heard_at = now

    def heartbeat(self, now: float) -> None:
        """Note a heartbeat: the first one arms the check."""
        self.heard_at = now
        if self.due_s is None:
            self.due_s = now + self.timeout_s

    def expired(self, now: float, link_ok: bool) -> bool:
        """At ``due_s``: return whether the link is lost (else look again later)."""
        self.due_s = None
        if not link_ok:
            return False
        quiet = now - self.heard_at
        if quiet < self.timeout_s:  # heard from since: wait for the rest
            self.due_s = now + (self.timeout_s - quiet)
            return False
        return True


class SigningWatch:
    """MAVLink 2 signing as seen from here: does the vehicle sign, do we?"""

    def __init__(self, have_key: bool) -> None:
        self.have_key = have_key
        self.vehicle_signs = False
        self.bad_signatures = 0

    def signed_frame(self) -> str | None:
        """Note a signed frame; return a warning the first time, if it matters."""
        if self.vehicle_signs:
            return None
        self.vehicle_signs = True
        if self.have_key:
            return None
        return (
            "the vehicle signs its MAVLink traffic; it ignores unsigned "
            "commands on its telemetry ports: set vehicle.signing_key_file"
        )

    def bad_signature(self) -> str | None:
        """Note a frame that failed the signature check; warn the first time."""
        self.bad_signatures += 1
        if self.bad_signatures > 1:
            return None
        return (
            "vehicle frames fail the signature check: "
            "vehicle.signing_key_file does not match the autopilot's key"
        )

    def state(self, heard: bool) -> str:
        """Return the signing state for the link's status."""
        if not self.have_key:
            return "vehicle signs, we do not" if self.vehicle_signs else "off"
        if self.bad_signatures and not self.vehicle_signs:
            return "bad signatures from the vehicle: wrong key?"
        if self.vehicle_signs or not heard:
            return "on"
        return "on (vehicle unsigned)"

    def no_ack_hint(self) -> str:
        """Return why commands may go unacknowledged, or ``""``."""
        if self.vehicle_signs and not self.have_key:
            return (
                "; the autopilot signs its traffic and ignores unsigned "
                "commands: set vehicle.signing_key_file"
            )
        if self.have_key and self.bad_signatures:
            return "; the vehicle's signatures fail: wrong signing key?"
        return ""
