"""The hot path's decoder of JSON sample messages, equal to ``decode_packet``.

:func:`~wristlinkd.core.protocol.decode_packet` validates every message with
pydantic: a model object per message and per sample, then the samples
rebuilt from them. A watch streaming 100 ``imu`` messages a second pays that
each time. :func:`decode_samples_json` does the same checks in one call of
msgspec's C decoder (parsing and the schema's checks together, into structs
with no per-field Python code), for the two messages that carry samples
(``imu`` and ``batch``), and builds the samples from them. It runs once
per 100 Hz sample with the daemon asleep in between, its caches cold:
``wristlinkd bench watch`` measures it that way (``cold_`` figures) beside
``decode_packet``.

It never decides a rejection: it returns ``(seq, samples)`` only for a
message ``decode_packet`` accepts as an :class:`~wristlinkd.core.protocol.Imu`
or :class:`~wristlinkd.core.protocol.Batch` with exactly those samples, and
``None`` for anything else (a hello, an error of any kind, anything it is
not sure of), so the caller asks ``decode_packet``, whose answer, packet or
``PacketError``, is the contract (a property test holds the two equal). The
checks are the schema's (watch-protocol.md section 4): no field unknown or
missing, exact JSON types (a JSON integer is a number, ``true`` is not),
finite numbers within their ranges, the sequence number a ``u32``; then the
meaning checks of ``decode_packet`` itself (batch size, watch-time order,
unit quaternions), and the text must be UTF-8.
"""

from __future__ import annotations

import math
from typing import Annotated

import msgspec

from wristlinkd.core.protocol import (
    DEFAULT_LIMITS,
    MAX_ACC_M_S2,
    MAX_GYRO_RAD_S,
    MAX_MAG_UT,
    MAX_SEQ,
    MAX_T_MS,
    QUAT_NORM_TOLERANCE,
    DecodeLimits,
)
from wristlinkd.core.signals import ImuSample

__all__ = ["decode_samples_json"]

_Acc = Annotated[float, msgspec.Meta(ge=-MAX_ACC_M_S2, le=MAX_ACC_M_S2)]
_Gyro = Annotated[float, msgspec.Meta(ge=-MAX_GYRO_RAD_S, le=MAX_GYRO_RAD_S)]
_Mag = Annotated[float, msgspec.Meta(ge=-MAX_MAG_UT, le=MAX_MAG_UT)]
_QuatPart = Annotated[float, msgspec.Meta(ge=-1.1, le=1.1)]
_TimeMs = Annotated[float, msgspec.Meta(ge=0.0, le=MAX_T_MS)]
_Seq = Annotated[int, msgspec.Meta(ge=0, le=MAX_SEQ)]


class _Sample(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    t_ms: _TimeMs
    acc: tuple[_Acc, _Acc, _Acc]
    gyro: tuple[_Gyro, _Gyro, _Gyro] | None = None
    lin: tuple[_Acc, _Acc, _Acc] | None = None
    quat: tuple[_QuatPart, _QuatPart, _QuatPart, _QuatPart] | None = None
    mag: tuple[_Mag, _Mag, _Mag] | None = None


class _Imu(_Sample, tag_field="type", tag="imu", kw_only=True):
    seq: _Seq


class _Batch(msgspec.Struct, forbid_unknown_fields=True, tag_field="type", tag="batch"):
    seq: _Seq
    samples: list[_Sample]


_decode = msgspec.json.Decoder(_Imu | _Batch).decode


def _sample(s: _Sample) -> ImuSample:
    q = s.quat
    if q is not None:
        w, x, y, z = q
        if abs(math.sqrt(w * w + x * x + y * y + z * z) - 1.0) > QUAT_NORM_TOLERANCE:
            raise ValueError
    return ImuSample(s.t_ms, s.acc, s.gyro, s.lin, q, s.mag)


def decode_samples_json(
    data: bytes, limits: DecodeLimits = DEFAULT_LIMITS
) -> tuple[int, tuple[ImuSample, ...]] | None:
    """Return ``(seq, samples)`` of a valid JSON ``imu`` or ``batch``, else None.

    ``None`` is no verdict: the message may be valid (another type), invalid,
    or beyond what this decoder checks; ask ``decode_packet``. Never raises.
    """
    if len(data) > limits.max_text_bytes or data[:1] != b"{":
        return None
    try:
        data.decode("utf-8")  # what the WebSocket layer refuses, refused here
        message = _decode(data)
        if type(message) is _Imu:
            return message.seq, (_sample(message),)
        assert type(message) is _Batch
        raw = message.samples
        if not 0 < len(raw) <= limits.max_batch_samples:
            return None
        out = []
        previous = -math.inf
        for item in raw:
            sample = _sample(item)
            if not sample.watch_time_ms > previous:
                return None
            previous = sample.watch_time_ms
            out.append(sample)
        return message.seq, tuple(out)
    except (msgspec.MsgspecError, ValueError):
        return None
