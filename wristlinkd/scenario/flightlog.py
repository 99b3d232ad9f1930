"""What left the daemon, read back from its flight log.

:func:`read_setpoints` parses every ``.tlog`` in a directory (the daemon's
``$STATE_DIRECTORY/tlogs``) and returns each SET_POSITION_TARGET_LOCAL_NED
the daemon sent, stamped with the wall time it was written (the tlog writer
flushes at least once a second).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = ["SentSetpoint", "read_setpoints"]


@dataclass(frozen=True, slots=True)
class SentSetpoint:
    """One SET_POSITION_TARGET_LOCAL_NED the daemon sent (body frame, NED).

    Attributes:
        wall_s: when it was written to the flight log (Unix seconds).
        vx_m_s, vy_m_s, vz_m_s: forward, right, down.
        yaw_rate_rad_s: clockwise positive.
    """

    wall_s: float
    vx_m_s: float
    vy_m_s: float
    vz_m_s: float
    yaw_rate_rad_s: float

    @property
    def is_zero(self) -> bool:
        """Return whether it commands no motion at all."""
        return (
            self.vx_m_s == 0.0
            and self.vy_m_s == 0.0
            and self.vz_m_s == 0.0
            and self.yaw_rate_rad_s == 0.0
        )


_STAMP = struct.Struct(">Q")
_SET_POSITION_TARGET_LOCAL_NED = 84


def _frame_length(data: bytes, at: int) -> int | None:
    """Return the length of the MAVLink frame at ``at`` (None: not one, or cut)."""
    if at >= len(data):
        return None
    if data[at] == 0xFD and at + 3 <= len(data):
        signed = data[at + 2] & 0x01
        return 12 + data[at + 1] + (13 if signed else 0)
    if data[at] == 0xFE and at + 2 <= len(data):
        return 8 + data[at + 1]
    return None


def read_setpoints(directory: Path) -> list[SentSetpoint]:
    """Return every setpoint in the ``.tlog`` files of ``directory``, oldest first.

    A file cut short (the daemon was killed) ends at its last whole record.
    """
    codec = mavlink.MAVLink(None)
    codec.robust_parsing = True
    out: list[SentSetpoint] = []
    for path in sorted(directory.glob("*.tlog")):
        data = path.read_bytes()
        at = 0
        while at + _STAMP.size < len(data):
            (stamp_us,) = _STAMP.unpack_from(data, at)
            n = _frame_length(data, at + _STAMP.size)
            if n is None or at + _STAMP.size + n > len(data):
                break
            frame = data[at + _STAMP.size : at + _STAMP.size + n]
            at += _STAMP.size + n
            msgid = (
                frame[7] | frame[8] << 8 | frame[9] << 16 if frame[0] == 0xFD else -1
            )
            if msgid != _SET_POSITION_TARGET_LOCAL_NED:
                continue
            try:
                msg = codec.decode(bytearray(frame))
            except Exception:  # a damaged record: skip it, keep reading
                continue
            out.append(
                SentSetpoint(
                    stamp_us / 1e6, msg.vx, msg.vy, msg.vz, float(msg.yaw_rate)
                )
            )
    out.sort(key=lambda s: s.wall_s)
    return out
