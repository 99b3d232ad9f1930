"""The one entry point of every network byte, and the JSON text encoding.

Every network byte passes :func:`decode_packet` first (STYLE.md section 6):

1. **size** before parsing (:class:`~.messages.DecodeLimits`);
2. **tag** (UDP only): HMAC-SHA256 over the whole datagram, before the body
   is parsed (:mod:`.binary`);
3. **schema**: pydantic, ``extra="forbid"``, strict types, finite floats;
4. **meaning**: version, ranges (acceleration, rates, quaternion norm),
   sample order inside a batch.

``decode_packet`` returns a packet or raises :class:`PacketError`; anything
else is a bug. JSON text (WebSocket text frames, HTTP bodies) is decoded
here, the binary encoding in :mod:`.binary`; :func:`encode_json` and
:func:`decode_downlink_json` are the JSON side of the other directions.
"""

from __future__ import annotations

import json
from typing import Annotated

from pydantic import Field, TypeAdapter, ValidationError

from wristlinkd.core.errors import PacketError, PacketErrorCode
from wristlinkd.core.protocol.binary import decode_binary
from wristlinkd.core.protocol.messages import (
    DEFAULT_LIMITS,
    MAX_SEQ,
    PROTOCOL_VERSION,
    Batch,
    Bye,
    DecodeLimits,
    Downlink,
    ErrorReply,
    Haptic,
    Hello,
    Imu,
    Packet,
    Post,
    StateReport,
    Welcome,
    check_samples,
    packet_error,
    samples_of,
)

__all__ = ["decode_downlink_json", "decode_packet", "encode_json"]

JsonPacket = Annotated[Hello | Imu | Batch | Post, Field(discriminator="type")]
_JSON_PACKET: TypeAdapter[Hello | Imu | Batch | Post] = TypeAdapter(JsonPacket)


def _seq_of(data: bytes) -> int | None:
    """Return the ``seq`` of a rejected JSON message, when it has a valid one."""
    try:
        obj = json.loads(data)
    except (ValueError, RecursionError):
        return None
    seq = obj.get("seq") if isinstance(obj, dict) else None
    return seq if type(seq) is int and 0 <= seq <= MAX_SEQ else None


def _decode_json(data: bytes, limits: DecodeLimits) -> Hello | Imu | Batch | Post:
    if len(data) > limits.max_text_bytes:
        raise PacketError(
            PacketErrorCode.TOO_LARGE,
            f"messages are limited to {limits.max_text_bytes} bytes",
        )
    if not data.lstrip().startswith(b"{"):
        raise PacketError(PacketErrorCode.MALFORMED, "a message is one JSON object")
    try:
        packet = _JSON_PACKET.validate_json(data)
    except ValidationError as e:
        error = packet_error(e)
        raise PacketError(error.code, error.detail, _seq_of(data)) from None
    if isinstance(packet, Hello | Post) and packet.protocol != PROTOCOL_VERSION:
        raise PacketError(
            PacketErrorCode.UNSUPPORTED_VERSION,
            f"this daemon speaks protocol {PROTOCOL_VERSION}",
        )
    if not isinstance(packet, Hello):
        check_samples(samples_of(packet), packet.seq, limits)
    return packet


def decode_packet(
    data: bytes,
    *,
    binary: bool = False,
    key: bytes | None = None,
    limits: DecodeLimits = DEFAULT_LIMITS,
) -> Packet:
    """Decode one uplink message (watch-protocol.md sections 4-5).

    Args:
        data: the message as received (a text frame's UTF-8 bytes, a binary
            frame, an HTTP body or a UDP datagram).
        binary: whether ``data`` uses the binary encoding.
        key: the HMAC-SHA256 key (the pairing token's UTF-8 bytes) for UDP
            datagrams, whose last 32 bytes are the tag; ``None`` for WebSocket.
        limits: the size limits.

    Returns:
        The packet: :class:`Hello`, :class:`Imu`, :class:`Batch`, :class:`Post`
        (JSON), :class:`BinaryImu` or :class:`UdpHello` (binary).

    Raises:
        PacketError: for anything invalid; nothing else.
    """
    if binary or key is not None:
        return decode_binary(data, key, limits)
    return _decode_json(data, limits)


def encode_json(message: Downlink | Hello | Imu | Batch | Post) -> str:
    """Return a message as one line of JSON text (fields with None omitted)."""
    return json.dumps(
        message.model_dump(mode="json", exclude_none=True),
        separators=(",", ":"),
        allow_nan=False,
    )


# -- decoding downlink (what a watch does; the reference client uses it) -----


def decode_downlink_json(text: str | bytes) -> Downlink:
    """Decode a JSON downlink message (for watch clients and tests).

    Raises:
        PacketError: MALFORMED, SCHEMA or UNKNOWN_TYPE.
    """
    try:
        return _DOWNLINK.validate_json(text)
    except ValidationError as e:
        raise packet_error(e) from None


_DOWNLINK: TypeAdapter[Welcome | Haptic | StateReport | ErrorReply | Bye] = TypeAdapter(
    Annotated[
        Welcome | Haptic | StateReport | ErrorReply | Bye,
        Field(discriminator="type"),
    ]
)
