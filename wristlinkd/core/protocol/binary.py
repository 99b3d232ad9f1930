"""The watch protocol's compact binary encoding (watch-protocol.md section 5).

Little-endian layouts (the ``_HEADER``, ``_IMU_HEAD`` ... structs below),
in WebSocket binary frames and in UDP datagrams, whose HMAC-SHA256 tag over
the whole datagram is checked before the body is parsed. The daemon's side:
:func:`decode_binary` (reached through
:func:`~wristlinkd.core.protocol.codec.decode_packet`) and
:func:`encode_binary`; the watch's side, for the reference client and the
tests: :func:`encode_binary_imu`, :func:`encode_udp_hello` and
:func:`decode_downlink_binary`.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import re
import struct
from collections.abc import Sequence
from enum import IntEnum

from wristlinkd.core.errors import PacketError, PacketErrorCode, UsageError
from wristlinkd.core.haptics import CueKind
from wristlinkd.core.machine_types import Gesture, State
from wristlinkd.core.protocol.messages import (
    CUE_CODES,
    ERROR_CODES,
    GESTURE_CODES,
    MAGIC,
    MAX_ACC_M_S2,
    MAX_GYRO_RAD_S,
    MAX_MAG_UT,
    MAX_SEQ,
    MAX_T_MS,
    NO_GESTURE,
    PROTOCOL_VERSION,
    STATE_CODES,
    TAG_BYTES,
    UDP_HELLO_MIN_BYTES,
    BinaryImu,
    Bye,
    DecodeLimits,
    ErrorReply,
    Haptic,
    Role,
    StateReport,
    UdpHello,
    UdpWelcome,
    check_samples,
)
from wristlinkd.core.signals import ImuSample

__all__ = [
    "FLAG_GYRO",
    "FLAG_LIN",
    "FLAG_MAG",
    "FLAG_QUAT",
    "WireType",
    "decode_binary",
    "decode_downlink_binary",
    "encode_binary",
    "encode_binary_imu",
    "encode_udp_hello",
]

# Binary layouts (watch-protocol.md section 5), all little-endian.
_HEADER = struct.Struct("<2sBBQI")  # magic, version, type, session, seq
_IMU_HEAD = struct.Struct("<dBB")  # t0_ms, flags, count
_F32 = struct.Struct("<f")
_UDP_HELLO = struct.Struct("<B8sB")  # role, nonce, watch_id length
_WELCOME_BODY = struct.Struct("<8sB")  # nonce, role
_HAPTIC_BODY = struct.Struct("<Bffff")  # kind, level, pulse_hz, duration_s, ttl_s
_ERROR_BODY = struct.Struct("<BIB")  # code, seq of the rejected packet (or max), len
_STATE_HEAD = struct.Struct("<BBB")  # state, gesture, accepted


class WireType(IntEnum):
    """The binary message types (section 5.1)."""

    IMU = 0x01
    HELLO = 0x02
    WELCOME = 0x81
    HAPTIC = 0x82
    STATE = 0x83
    ERROR = 0x84
    BYE = 0x85


FLAG_GYRO = 0x01
FLAG_LIN = 0x02
FLAG_QUAT = 0x04
FLAG_MAG = 0x08
_FLAG_FIELDS = ((FLAG_GYRO, 3), (FLAG_LIN, 3), (FLAG_QUAT, 4), (FLAG_MAG, 3))
_BLOCK_CACHE: dict[int, struct.Struct] = {}


def _block(flags: int) -> struct.Struct:
    """Return the struct of one sample block for ``flags`` (dt_ms, acc, ...)."""
    block = _BLOCK_CACHE.get(flags)
    if block is None:
        floats = 4 + sum(n for bit, n in _FLAG_FIELDS if flags & bit)
        block = _BLOCK_CACHE[flags] = struct.Struct(f"<{floats}f")
    return block


_BOUNDS_CACHE: dict[int, tuple[tuple[float, str], ...]] = {}
_FIELD_BOUNDS = (
    (FLAG_GYRO, 3, MAX_GYRO_RAD_S, "gyro"),
    (FLAG_LIN, 3, MAX_ACC_M_S2, "lin"),
    (FLAG_QUAT, 4, 1.1, "quat"),
    (FLAG_MAG, 3, MAX_MAG_UT, "mag"),
)


def _bounds(flags: int) -> tuple[tuple[float, str], ...]:
    """Return (bound, field name) of each float of a sample block, dt_ms first."""
    bounds = _BOUNDS_CACHE.get(flags)
    if bounds is None:
        parts = [(MAX_T_MS, "dt_ms")] + [(MAX_ACC_M_S2, "acc")] * 3
        for bit, n, bound, name in _FIELD_BOUNDS:
            if flags & bit:
                parts += [(bound, name)] * n
        bounds = _BOUNDS_CACHE[flags] = tuple(parts)
    return bounds


def _sample(t0_ms: float, v: tuple[float, ...], flags: int, seq: int) -> ImuSample:
    """Return the sample of one (already bounds-checked) block."""
    t_ms = t0_ms + v[0]
    if not 0.0 <= t_ms <= MAX_T_MS:
        raise PacketError(
            PacketErrorCode.OUT_OF_RANGE, "t_ms must be in [0, 1e15]", seq
        )
    i = 4
    gyro = lin = mag = None
    quat = None
    if flags & FLAG_GYRO:
        gyro, i = (v[i], v[i + 1], v[i + 2]), i + 3
    if flags & FLAG_LIN:
        lin, i = (v[i], v[i + 1], v[i + 2]), i + 3
    if flags & FLAG_QUAT:
        quat, i = (v[i], v[i + 1], v[i + 2], v[i + 3]), i + 4
    if flags & FLAG_MAG:
        mag = (v[i], v[i + 1], v[i + 2])
    return ImuSample(t_ms, (v[1], v[2], v[3]), gyro, lin, quat, mag)


def _tag(key: bytes, data: bytes) -> bytes:
    return hmac.new(key, data, hashlib.sha256).digest()


def _verified_end(data: bytes, key: bytes | None) -> int:
    """Return where the message ends (before the tag), having checked the tag.

    Raises:
        PacketError: MALFORMED (too short) or BAD_TAG.
    """
    end = len(data)
    if key is not None:
        if end < _HEADER.size + TAG_BYTES:
            raise PacketError(PacketErrorCode.MALFORMED, "datagram too short")
        end -= TAG_BYTES
        if not hmac.compare_digest(_tag(key, data[:end]), data[end:]):
            raise PacketError(PacketErrorCode.BAD_TAG, "HMAC-SHA256 tag does not match")
    elif end < _HEADER.size:
        raise PacketError(PacketErrorCode.MALFORMED, "packet too short")
    return end


def _decode_imu_body(
    data: bytes, offset: int, end: int, session: int, seq: int, limits: DecodeLimits
) -> BinaryImu:
    if end - offset < _IMU_HEAD.size:
        raise PacketError(PacketErrorCode.MALFORMED, "imu packet too short", seq)
    t0_ms, flags, count = _IMU_HEAD.unpack_from(data, offset)
    offset += _IMU_HEAD.size
    if flags & ~(FLAG_GYRO | FLAG_LIN | FLAG_QUAT | FLAG_MAG):
        raise PacketError(PacketErrorCode.SCHEMA, "unknown flag bits", seq)
    if count == 0:
        raise PacketError(PacketErrorCode.SCHEMA, "count must be at least 1", seq)
    if count > limits.max_batch_samples:
        raise PacketError(
            PacketErrorCode.BATCH_TOO_LARGE,
            f"at most {limits.max_batch_samples} samples per packet",
            seq,
        )
    block = _block(flags)
    if end - offset != count * block.size:
        raise PacketError(
            PacketErrorCode.MALFORMED, "length does not match count and flags", seq
        )
    if not math.isfinite(t0_ms):
        raise PacketError(PacketErrorCode.NOT_FINITE, "t0_ms must be finite", seq)
    bounds = _bounds(flags)
    rows = list(block.iter_unpack(data[offset:end]))
    for values in rows:
        # One comparison per value (NaN fails it too); say why only on failure.
        for v, (bound, name) in zip(values, bounds, strict=True):
            if not -bound <= v <= bound:
                if not math.isfinite(v):
                    raise PacketError(
                        PacketErrorCode.NOT_FINITE, f"{name} must be finite", seq
                    )
                raise PacketError(
                    PacketErrorCode.OUT_OF_RANGE,
                    f"{name} must be within +-{bound:g}",
                    seq,
                )
    samples = [_sample(t0_ms, values, flags, seq) for values in rows]
    check_samples(samples, seq, limits)
    return BinaryImu(session, seq, tuple(samples))


def decode_binary(
    data: bytes, key: bytes | None, limits: DecodeLimits
) -> BinaryImu | UdpHello:
    limit = limits.max_datagram_bytes if key is not None else limits.max_binary_bytes
    if len(data) > limit:
        raise PacketError(
            PacketErrorCode.TOO_LARGE, f"binary packets are limited to {limit} bytes"
        )
    end = _verified_end(data, key)
    magic, version, kind, session, seq = _HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise PacketError(PacketErrorCode.MALFORMED, "bad magic (expected 'WL')")
    if version != PROTOCOL_VERSION:
        raise PacketError(
            PacketErrorCode.UNSUPPORTED_VERSION,
            f"this daemon speaks protocol {PROTOCOL_VERSION}",
            seq,
        )
    if kind == WireType.IMU:
        return _decode_imu_body(data, _HEADER.size, end, session, seq, limits)
    if kind == WireType.HELLO:
        if key is None:
            raise PacketError(
                PacketErrorCode.UNEXPECTED,
                "binary hello is for UDP; send a JSON hello first",
                seq,
            )
        return _decode_udp_hello(data, end, seq)
    raise PacketError(PacketErrorCode.UNKNOWN_TYPE, "unknown binary type", seq)


def _decode_udp_hello(data: bytes, end: int, seq: int) -> UdpHello:
    offset = _HEADER.size
    if len(data) < UDP_HELLO_MIN_BYTES:
        raise PacketError(
            PacketErrorCode.MALFORMED,
            f"pad the hello to at least {UDP_HELLO_MIN_BYTES} bytes",
            seq,
        )
    role, nonce, id_len = _UDP_HELLO.unpack_from(data, offset)
    offset += _UDP_HELLO.size
    if role not in (Role.PILOT, Role.OBSERVER):
        raise PacketError(PacketErrorCode.SCHEMA, "role must be 0 or 1", seq)
    if id_len == 0 or offset + id_len > end:
        raise PacketError(PacketErrorCode.MALFORMED, "bad watch_id length", seq)
    raw_id = data[offset : offset + id_len]
    # The rest up to the tag is zero padding (so the welcome always fits).
    if any(data[offset + id_len : end]):
        raise PacketError(PacketErrorCode.MALFORMED, "padding must be zero", seq)
    try:
        watch_id = raw_id.decode("ascii")
    except UnicodeDecodeError:
        raise PacketError(
            PacketErrorCode.SCHEMA, "watch_id must be ASCII", seq
        ) from None
    if len(watch_id) > 64 or not re.fullmatch(r"[A-Za-z0-9._:@-]+", watch_id):
        raise PacketError(
            PacketErrorCode.SCHEMA, "watch_id must match [A-Za-z0-9._:@-]{1,64}", seq
        )
    return UdpHello(watch_id, Role(role), nonce, len(data))


# -- encoding ----------------------------------------------------------------


def _short(text: str, room: int) -> bytes:
    raw = text.encode("utf-8", "replace")[: max(0, min(255, room))]
    return raw.decode("utf-8", "ignore").encode("utf-8")


def _finish(body: bytes, key: bytes | None) -> bytes:
    return body + _tag(key, body) if key is not None else body


def encode_binary(
    message: Haptic | StateReport | ErrorReply | Bye | UdpWelcome,
    *,
    session: int = 0,
    seq: int = 0,
    key: bytes | None = None,
    max_bytes: int | None = None,
) -> bytes:
    """Return a downlink message in the binary encoding (section 5.4-5.5).

    Args:
        message: the message.
        session: the UDP session (0 on WebSocket).
        seq: the daemon's own downlink sequence number.
        key: the HMAC key for UDP (the tag is appended), else ``None``.
        max_bytes: the reply must not exceed this (UDP: the request's size);
            texts are shortened to fit.

    Raises:
        UsageError: if even the shortest form does not fit in ``max_bytes``.
    """
    tag_len = TAG_BYTES if key is not None else 0
    budget = (max_bytes if max_bytes is not None else 1 << 16) - tag_len
    if isinstance(message, UdpWelcome):
        head = _HEADER.pack(
            MAGIC, PROTOCOL_VERSION, WireType.WELCOME, message.session, seq
        )
        body = head + _WELCOME_BODY.pack(message.nonce, message.role)
    elif isinstance(message, Haptic):
        head = _HEADER.pack(MAGIC, PROTOCOL_VERSION, WireType.HAPTIC, session, seq)
        body = head + _HAPTIC_BODY.pack(
            CUE_CODES.index(CueKind(message.kind)),
            message.level,
            message.pulse_hz,
            message.duration_s,
            message.ttl_s,
        )
    elif isinstance(message, ErrorReply):
        head = _HEADER.pack(MAGIC, PROTOCOL_VERSION, WireType.ERROR, session, seq)
        room = budget - len(head) - _ERROR_BODY.size
        text = _short(message.message, room)
        ref = MAX_SEQ if message.seq is None else message.seq
        code = ERROR_CODES.index(PacketErrorCode(message.code))
        body = head + _ERROR_BODY.pack(code, ref, len(text)) + text
    elif isinstance(message, StateReport):
        head = _HEADER.pack(MAGIC, PROTOCOL_VERSION, WireType.STATE, session, seq)
        gesture = (
            NO_GESTURE
            if message.gesture is None
            else GESTURE_CODES.index(Gesture(message.gesture))
        )
        fixed = head + _STATE_HEAD.pack(
            STATE_CODES.index(State(message.state)), gesture, int(message.accepted)
        )
        room = budget - len(fixed) - 2
        phase = _short(message.phase, min(32, room))
        text = _short(message.message, room - len(phase))
        body = fixed + bytes((len(phase),)) + phase + bytes((len(text),)) + text
    else:
        head = _HEADER.pack(MAGIC, PROTOCOL_VERSION, WireType.BYE, session, seq)
        text = _short(message.reason, budget - len(head) - 1)
        body = head + bytes((len(text),)) + text
    if len(body) > budget:
        raise UsageError(
            f"a {type(message).__name__} needs {len(body) + tag_len} bytes"
        )
    return _finish(body, key)


def encode_binary_imu(
    samples: Sequence[ImuSample],
    *,
    seq: int,
    session: int = 0,
    key: bytes | None = None,
) -> bytes:
    """Return samples as one binary IMU packet (section 5.2), as a watch sends it.

    Optional fields go in only when every sample has them.

    Raises:
        UsageError: with no samples, more than 255, or samples out of order.
    """
    if not 0 < len(samples) <= 255:
        raise UsageError("a binary IMU packet carries 1..255 samples")
    flags = 0
    if all(s.gyro_rad_s is not None for s in samples):
        flags |= FLAG_GYRO
    if all(s.lin_m_s2 is not None for s in samples):
        flags |= FLAG_LIN
    if all(s.quat_wxyz is not None for s in samples):
        flags |= FLAG_QUAT
    if all(s.mag_ut is not None for s in samples):
        flags |= FLAG_MAG
    t0 = samples[0].watch_time_ms
    block = _block(flags)
    parts = [
        _HEADER.pack(MAGIC, PROTOCOL_VERSION, WireType.IMU, session, seq),
        _IMU_HEAD.pack(t0, flags, len(samples)),
    ]
    for s in samples:
        values: list[float] = [s.watch_time_ms - t0, *s.acc_m_s2]
        for bit, vec in (
            (FLAG_GYRO, s.gyro_rad_s),
            (FLAG_LIN, s.lin_m_s2),
            (FLAG_QUAT, s.quat_wxyz),
            (FLAG_MAG, s.mag_ut),
        ):
            if flags & bit and vec is not None:
                values.extend(vec)
        parts.append(block.pack(*values))
    return _finish(b"".join(parts), key)


def encode_udp_hello(
    watch_id: str,
    *,
    nonce: bytes,
    key: bytes,
    role: Role = Role.PILOT,
    pad_to: int = 128,
) -> bytes:
    """Return a UDP hello (section 5.3), zero-padded to ``pad_to`` bytes.

    Raises:
        UsageError: for a nonce that is not 8 bytes or a watch id too long.
    """
    raw = watch_id.encode("ascii")
    if len(nonce) != 8 or not 0 < len(raw) <= 64:
        raise UsageError("nonce must be 8 bytes and watch_id 1..64 ASCII characters")
    body = (
        _HEADER.pack(MAGIC, PROTOCOL_VERSION, WireType.HELLO, 0, 0)
        + _UDP_HELLO.pack(role, nonce, len(raw))
        + raw
    )
    body += bytes(max(0, pad_to - TAG_BYTES - len(body)))
    return _finish(body, key)


def decode_downlink_binary(
    data: bytes, *, key: bytes | None = None
) -> Haptic | StateReport | ErrorReply | Bye | UdpWelcome:
    """Decode a binary downlink message (for watch clients and tests).

    Raises:
        PacketError: BAD_TAG, MALFORMED, UNKNOWN_TYPE or SCHEMA.
    """
    end = _verified_end(data, key)
    magic, version, kind, session, _seq = _HEADER.unpack_from(data, 0)
    if magic != MAGIC or version != PROTOCOL_VERSION:
        raise PacketError(PacketErrorCode.MALFORMED, "bad magic or version")
    body = data[_HEADER.size : end]
    try:
        if kind == WireType.WELCOME:
            nonce, role = _WELCOME_BODY.unpack(body)
            return UdpWelcome(session, nonce, Role(role))
        if kind == WireType.HAPTIC:
            k, level, pulse, duration, ttl = _HAPTIC_BODY.unpack(body)
            return Haptic(
                kind=CUE_CODES[k].value,
                level=level,
                pulse_hz=pulse,
                duration_s=duration,
                ttl_s=ttl,
            )
        if kind == WireType.ERROR:
            code, ref, n = _ERROR_BODY.unpack_from(body)
            text = body[_ERROR_BODY.size : _ERROR_BODY.size + n].decode()
            return ErrorReply(
                code=ERROR_CODES[code].value,
                message=text,
                seq=None if ref == MAX_SEQ else ref,
            )
        if kind == WireType.STATE:
            s, g, accepted = _STATE_HEAD.unpack_from(body)
            i = _STATE_HEAD.size
            phase = body[i + 1 : i + 1 + body[i]].decode()
            i += 1 + body[i]
            text = body[i + 1 : i + 1 + body[i]].decode()
            return StateReport(
                state=STATE_CODES[s].value,
                phase=phase,
                gesture=None if g == NO_GESTURE else GESTURE_CODES[g].value,
                accepted=bool(accepted),
                message=text,
            )
        if kind == WireType.BYE:
            return Bye(reason=body[1 : 1 + body[0]].decode())
    except (struct.error, IndexError, ValueError) as e:
        raise PacketError(PacketErrorCode.MALFORMED, "bad downlink body") from e
    raise PacketError(PacketErrorCode.UNKNOWN_TYPE, "unknown binary type")
