"""The watch wire protocol v1: its messages, ``decode_packet()`` and the encoders.

watch-protocol.md is the contract; this package is its one implementation,
and callers import from here:

* :mod:`.messages`: the limits, the binary codes, the pydantic models of the
  JSON messages of both directions, the decoded binary packets, and the
  checks of meaning the schema cannot express;
* :mod:`.codec`: :func:`decode_packet`, which every network byte passes
  first (size, tag, schema, meaning: STYLE.md section 6), and the JSON text
  encoding;
* :mod:`.binary`: the compact little-endian binary encoding (WebSocket
  binary frames, UDP datagrams with an HMAC tag), watch-protocol.md
  section 5.

Stateful checks (hello first, sequence order, rates, replay windows, pilot
arbitration) belong to :mod:`wristlinkd.core.peers`.
"""

from __future__ import annotations

from wristlinkd.core.protocol.binary import (
    WireType,
    decode_downlink_binary,
    encode_binary,
    encode_binary_imu,
    encode_udp_hello,
)
from wristlinkd.core.protocol.codec import (
    decode_downlink_json,
    decode_packet,
    encode_json,
)
from wristlinkd.core.protocol.messages import (
    CUE_CODES,
    DEFAULT_LIMITS,
    ERROR_CODES,
    GESTURE_CODES,
    MAGIC,
    MAX_ACC_M_S2,
    MAX_GYRO_RAD_S,
    MAX_MAG_UT,
    MAX_SEQ,
    MAX_T_MS,
    PROTOCOL_VERSION,
    QUAT_NORM_TOLERANCE,
    STATE_CODES,
    TAG_BYTES,
    UDP_HELLO_MIN_BYTES,
    Batch,
    BinaryImu,
    Bye,
    DecodeLimits,
    Downlink,
    ErrorReply,
    Haptic,
    Hello,
    Imu,
    Packet,
    Post,
    Role,
    Sample,
    StateReport,
    UdpHello,
    UdpWelcome,
    Welcome,
    error_reply,
    haptic_message,
    packet_error,
    samples_of,
    state_message,
)

__all__ = [
    "CUE_CODES",
    "DEFAULT_LIMITS",
    "ERROR_CODES",
    "GESTURE_CODES",
    "MAGIC",
    "MAX_ACC_M_S2",
    "MAX_GYRO_RAD_S",
    "MAX_MAG_UT",
    "MAX_SEQ",
    "MAX_T_MS",
    "PROTOCOL_VERSION",
    "QUAT_NORM_TOLERANCE",
    "STATE_CODES",
    "TAG_BYTES",
    "UDP_HELLO_MIN_BYTES",
    "Batch",
    "BinaryImu",
    "Bye",
    "DecodeLimits",
    "Downlink",
    "ErrorReply",
    "Haptic",
    "Hello",
    "Imu",
    "Packet",
    "Post",
    "Role",
    "Sample",
    "StateReport",
    "UdpHello",
    "UdpWelcome",
    "Welcome",
    "WireType",
    "decode_downlink_binary",
    "decode_downlink_json",
    "decode_packet",
    "encode_binary",
    "encode_binary_imu",
    "encode_json",
    "encode_udp_hello",
    "error_reply",
    "haptic_message",
    "packet_error",
    "samples_of",
    "state_message",
]
