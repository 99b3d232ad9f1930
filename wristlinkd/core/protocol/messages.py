"""The watch wire protocol's messages: limits, codes, the models of both directions.

watch-protocol.md sections 3-4 and 6-7: the pydantic models of the JSON
encoding (``extra="forbid"``, strict types, finite floats, the physical
ranges of section 4.3), the dataclasses of the binary packets once decoded
(:class:`BinaryImu`, :class:`UdpHello`, :class:`UdpWelcome`), the binary
codes in wire order, :class:`DecodeLimits`, and the checks of meaning the
schema cannot express (:func:`check_samples`). How the messages become bytes
and back is in :mod:`.codec` and :mod:`.binary`; callers import everything
from :mod:`wristlinkd.core.protocol`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from wristlinkd.core.effects import PushHaptic, PushState
from wristlinkd.core.errors import PacketError, PacketErrorCode, UsageError
from wristlinkd.core.haptics import CueKind, HapticCue
from wristlinkd.core.machine_types import Gesture, State
from wristlinkd.core.signals import ImuSample

PROTOCOL_VERSION = 1
MAGIC = b"WL"
TAG_BYTES = 32  # HMAC-SHA256, untruncated
#: A UDP hello is zero-padded to at least this, so every reply fits in it.
UDP_HELLO_MIN_BYTES = 96

# Physical ranges a wrist IMU can report (watch-protocol.md section 4.3).
MAX_ACC_M_S2 = 160.0  # 16 g, the largest common accelerometer range
MAX_GYRO_RAD_S = 40.0  # 2000 deg/s is 34.9 rad/s
MAX_MAG_UT = 2000.0
MAX_T_MS = 1e15  # ~31 700 years: any epoch or boot-relative clock in ms
MAX_SEQ = 2**32 - 1
QUAT_NORM_TOLERANCE = 0.1  # |q| must lie in [0.9, 1.1]

#: Binary codes, in wire order (append-only, watch-protocol.md section 5.6).
ERROR_CODES: tuple[PacketErrorCode, ...] = tuple(PacketErrorCode)
CUE_CODES: tuple[CueKind, ...] = (
    CueKind.ACK,
    CueKind.ALTITUDE,
    CueKind.TARGET,
    CueKind.OBSTACLE,
    CueKind.ALARM,
    CueKind.STOP,
)
STATE_CODES: tuple[State, ...] = tuple(State)
GESTURE_CODES: tuple[Gesture, ...] = tuple(Gesture)
NO_GESTURE = 0xFF


@dataclass(frozen=True, slots=True)
class DecodeLimits:
    """Size limits checked before any parsing (watch-protocol.md section 6).

    Attributes:
        max_text_bytes: largest JSON message (WebSocket text frame, HTTP body).
        max_binary_bytes: largest binary WebSocket frame.
        max_datagram_bytes: largest UDP datagram.
        max_batch_samples: most samples in one batch or binary packet.
    """

    max_text_bytes: int = 65536
    max_binary_bytes: int = 16384
    max_datagram_bytes: int = 1472
    max_batch_samples: int = 64

    def __post_init__(self) -> None:
        if not 0 < self.max_batch_samples <= 255:
            raise UsageError("max_batch_samples must be in 1..255 (a u8 on the wire)")
        for name in ("max_text_bytes", "max_binary_bytes", "max_datagram_bytes"):
            if getattr(self, name) < 128:
                raise UsageError(f"{name} must be at least 128 bytes")


DEFAULT_LIMITS = DecodeLimits()


class Role(IntEnum):
    """What a watch asks to be (watch-protocol.md section 3)."""

    PILOT = 0
    OBSERVER = 1


_ROLE_NAMES = {"pilot": Role.PILOT, "observer": Role.OBSERVER}


# -- JSON models -------------------------------------------------------------


class _Wire(BaseModel):
    model_config = ConfigDict(
        extra="forbid", frozen=True, strict=True, allow_inf_nan=False
    )


Acc = Annotated[float, Field(ge=-MAX_ACC_M_S2, le=MAX_ACC_M_S2)]
Gyro = Annotated[float, Field(ge=-MAX_GYRO_RAD_S, le=MAX_GYRO_RAD_S)]
Mag = Annotated[float, Field(ge=-MAX_MAG_UT, le=MAX_MAG_UT)]
QuatPart = Annotated[float, Field(ge=-1.1, le=1.1)]
TimeMs = Annotated[float, Field(ge=0.0, le=MAX_T_MS)]
Seq = Annotated[int, Field(ge=0, le=MAX_SEQ)]
WatchId = Annotated[
    str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9._:@-]+$")
]
ShortText = Annotated[str, Field(max_length=64)]


class Sample(_Wire):
    """One IMU sample (watch-protocol.md section 4.3); units SI, watch frame."""

    t_ms: TimeMs
    acc: tuple[Acc, Acc, Acc]
    gyro: tuple[Gyro, Gyro, Gyro] | None = None
    lin: tuple[Acc, Acc, Acc] | None = None
    quat: tuple[QuatPart, QuatPart, QuatPart, QuatPart] | None = None
    mag: tuple[Mag, Mag, Mag] | None = None

    def to_sample(self) -> ImuSample:
        """Return the core's value for this sample."""
        return ImuSample(
            watch_time_ms=self.t_ms,
            acc_m_s2=self.acc,
            gyro_rad_s=self.gyro,
            lin_m_s2=self.lin,
            quat_wxyz=self.quat,
            mag_ut=self.mag,
        )


class Hello(_Wire):
    """Uplink: first message on every WebSocket connection (section 4.1)."""

    type: Literal["hello"]
    protocol: int
    watch_id: WatchId
    token: Annotated[str, Field(min_length=1, max_length=256)]
    role: Literal["pilot", "observer"] = "pilot"
    device: ShortText = ""
    rate_hz: Annotated[float, Field(gt=0.0, le=1000.0)] | None = None
    haptics: bool = True

    @property
    def wanted_role(self) -> Role:
        """Return the role asked for."""
        return _ROLE_NAMES[self.role]


class Imu(Sample):
    """Uplink: one sample (section 4.2)."""

    type: Literal["imu"]
    seq: Seq


class Batch(_Wire):
    """Uplink: several samples in one message, oldest first (section 4.4)."""

    type: Literal["batch"]
    seq: Seq
    samples: tuple[Sample, ...] = Field(min_length=1)


class Post(_Wire):
    """Uplink over HTTP: a hello and a batch in one self-contained body (4.5)."""

    type: Literal["post"]
    protocol: int
    watch_id: WatchId
    token: Annotated[str, Field(min_length=1, max_length=256)]
    seq: Seq
    samples: tuple[Sample, ...] = Field(min_length=1)
    role: Literal["pilot", "observer"] = "pilot"

    @property
    def wanted_role(self) -> Role:
        """Return the role asked for."""
        return _ROLE_NAMES[self.role]


# -- binary packets (decoded, already validated) -----------------------------


@dataclass(frozen=True, slots=True)
class BinaryImu:
    """A binary IMU packet (WebSocket binary frame or UDP datagram, 5.2).

    Attributes:
        session: the UDP session from the welcome (0 on WebSocket).
        seq: the message sequence number.
        samples: the samples, oldest first.
    """

    session: int
    seq: int
    samples: tuple[ImuSample, ...]


@dataclass(frozen=True, slots=True)
class UdpHello:
    """A binary UDP hello (5.3); the HMAC tag has already been checked.

    Attributes:
        watch_id: the watch's name.
        role: the role asked for.
        nonce: 8 random bytes the welcome echoes.
        size: the datagram's size (replies must not exceed it).
    """

    watch_id: str
    role: Role
    nonce: bytes
    size: int


Packet = Hello | Imu | Batch | Post | BinaryImu | UdpHello


def samples_of(packet: Imu | Batch | Post | BinaryImu) -> tuple[ImuSample, ...]:
    """Return the samples a packet carries, oldest first."""
    if isinstance(packet, Imu):
        return (packet.to_sample(),)
    if isinstance(packet, BinaryImu):
        return packet.samples
    return tuple(s.to_sample() for s in packet.samples)


# -- downlink models ---------------------------------------------------------


class Welcome(_Wire):
    """Downlink: the answer to a valid hello (section 4.6)."""

    type: Literal["welcome"] = "welcome"
    protocol: int = PROTOCOL_VERSION
    role: Literal["pilot", "observer"]
    peer: str
    max_sample_rate_hz: float
    max_batch_samples: int
    message: str = ""


class Haptic(_Wire):
    """Downlink: a vibration cue (section 4.7, core/haptics.py)."""

    type: Literal["haptic"] = "haptic"
    kind: Literal["ack", "altitude", "target", "obstacle", "alarm", "stop"]
    level: Annotated[float, Field(ge=0.0, le=1.0)]
    pulse_hz: Annotated[float, Field(ge=0.0, le=100.0)]
    duration_s: Annotated[float, Field(ge=0.0, le=60.0)]
    ttl_s: Annotated[float, Field(ge=0.0, le=60.0)]


class StateReport(_Wire):
    """Downlink: the machine's state and the last gesture (section 4.8)."""

    type: Literal["state"] = "state"
    state: str
    phase: str
    gesture: str | None = None
    accepted: bool = True
    message: str = ""


class ErrorReply(_Wire):
    """Downlink: why a packet was rejected (section 4.9)."""

    type: Literal["error"] = "error"
    code: str
    message: str
    seq: int | None = None


class Bye(_Wire):
    """Downlink: the daemon closes this peer (section 4.10)."""

    type: Literal["bye"] = "bye"
    reason: str


Downlink = Welcome | Haptic | StateReport | ErrorReply | Bye


@dataclass(frozen=True, slots=True)
class UdpWelcome:
    """Downlink over UDP: the answer to a UDP hello (section 5.3).

    Attributes:
        session: the session id every later datagram must carry.
        nonce: the hello's nonce, echoed.
        role: the role granted.
    """

    session: int
    nonce: bytes
    role: Role


def haptic_message(effect: PushHaptic | HapticCue) -> Haptic:
    """Return the downlink message for a haptic effect or cue."""
    cue = effect.cue if isinstance(effect, PushHaptic) else effect
    return Haptic(
        kind=cue.kind.value,
        level=min(1.0, max(0.0, cue.level)),
        pulse_hz=cue.pulse_hz,
        duration_s=cue.duration_s,
        ttl_s=cue.ttl_s,
    )


def state_message(effect: PushState) -> StateReport:
    """Return the downlink message for a state effect."""
    return StateReport(
        state=effect.state.value,
        phase=effect.phase,
        gesture=None if effect.gesture is None else effect.gesture.value,
        accepted=effect.accepted,
        message=effect.message[:200],
    )


def error_reply(error: PacketError) -> ErrorReply:
    """Return the downlink message for a rejection."""
    return ErrorReply(code=error.code.value, message=error.detail, seq=error.seq)


# -- rejections ----------------------------------------------------------------

_SAFE = re.compile(r"[^A-Za-z0-9_.\- ]")

_CODE_OF_ERROR_TYPE = {
    "json_invalid": PacketErrorCode.MALFORMED,
    "json_type": PacketErrorCode.MALFORMED,
    "finite_number": PacketErrorCode.NOT_FINITE,
    "greater_than": PacketErrorCode.OUT_OF_RANGE,
    "greater_than_equal": PacketErrorCode.OUT_OF_RANGE,
    "less_than": PacketErrorCode.OUT_OF_RANGE,
    "less_than_equal": PacketErrorCode.OUT_OF_RANGE,
    "union_tag_invalid": PacketErrorCode.UNKNOWN_TYPE,
}


def _safe(text: str, limit: int = 40) -> str:
    """Return ``text`` cut to ``limit`` characters of a harmless alphabet."""
    return _SAFE.sub("?", text[:limit])


def packet_error(error: ValidationError) -> PacketError:
    """Return the :class:`PacketError` for a pydantic error (adapters use it too).

    The first error is mapped onto a code and a short, safe text.
    """
    first = error.errors(include_url=False, include_input=False)[0]
    kind = first["type"]
    code = _CODE_OF_ERROR_TYPE.get(kind, PacketErrorCode.SCHEMA)
    where = ".".join(_safe(str(part), 24) for part in first["loc"]) or "message"
    if kind == "union_tag_invalid":
        return PacketError(code, "unknown message type")
    return PacketError(code, f"{where}: {_safe(first['msg'], 80)}")


def check_samples(samples: Sequence[ImuSample], seq: int, limits: DecodeLimits) -> None:
    """Check meaning the schema cannot express (section 4.3).

    Raises:
        PacketError: BATCH_TOO_LARGE, OUT_OF_ORDER or OUT_OF_RANGE.
    """
    if len(samples) > limits.max_batch_samples:
        raise PacketError(
            PacketErrorCode.BATCH_TOO_LARGE,
            f"at most {limits.max_batch_samples} samples per message",
            seq,
        )
    previous = -math.inf
    for sample in samples:
        if not sample.watch_time_ms > previous:
            raise PacketError(
                PacketErrorCode.OUT_OF_ORDER,
                "samples must be in strictly increasing t_ms order",
                seq,
            )
        previous = sample.watch_time_ms
        q = sample.quat_wxyz
        if q is not None:
            norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
            if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
                raise PacketError(
                    PacketErrorCode.OUT_OF_RANGE,
                    "quat must be a unit quaternion [w, x, y, z]",
                    seq,
                )
