"""A firmware's parameters as the PARAM_* protocol sees them, sans I/O.

Names keep their order (PARAM_VALUE's index and count), each parameter its
MAV_PARAM_TYPE; PARAM_SET answers with the value it kept (a non-finite value
is not kept). PX4 carries integer parameters bytewise in PARAM_VALUE's float
(``bytewise_ints``); ArduPilot converts them to the float's value.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from wristlinkd.sim.wire import PARAM_INT32, Message

__all__ = ["Param", "Parameters"]


@dataclass(slots=True)
class Param:
    """One parameter: its value and its MAV_PARAM_TYPE."""

    value: float
    type: int


class Parameters:
    """The parameters by name, in the order PARAM_REQUEST_LIST sends them."""

    def __init__(
        self, defaults: Mapping[str, tuple[float, int]], *, bytewise_ints: bool
    ) -> None:
        """Start at ``defaults`` (name: (value, MAV_PARAM_TYPE))."""
        self._params = {
            name: Param(value, kind) for name, (value, kind) in defaults.items()
        }
        self._bytewise_ints = bytewise_ints

    def __len__(self) -> int:
        """Return how many names there are (an alias counts)."""
        return len(self._params)

    def __contains__(self, name: object) -> bool:
        """Return whether ``name`` is a parameter."""
        return name in self._params

    def __iter__(self) -> Iterator[str]:
        """Iterate over the names in order."""
        return iter(self._params)

    def __getitem__(self, name: str) -> Param:
        """Return a parameter (KeyError if there is none)."""
        return self._params[name]

    def alias(self, name: str, of: str) -> None:
        """Add ``name`` as a second name of ``of`` (one value)."""
        self._params[name] = self._params[of]

    def value_message(self, name: str) -> Message:
        """Return the PARAM_VALUE of ``name``."""
        names = list(self._params)
        p = self._params[name]
        return mavlink.MAVLink_param_value_message(
            name.encode(), self._encode(p), p.type, len(names), names.index(name)
        )

    def read(self, param_id: str | bytes, param_index: int) -> Message | None:
        """PARAM_REQUEST_READ: the PARAM_VALUE by index (>= 0) or by name."""
        names = list(self._params)
        if param_index >= 0:
            if param_index < len(names):
                return self.value_message(names[param_index])
            return None
        name = _param_name(param_id)
        return self.value_message(name) if name in self._params else None

    def write(self, param_id: str | bytes, wire: float) -> Message | None:
        """PARAM_SET: keep a finite value, return PARAM_VALUE (None: no such name)."""
        name = _param_name(param_id)
        p = self._params.get(name)
        if p is None:
            return None
        value = self._decode(p, wire)
        if math.isfinite(value):
            p.value = value
        return self.value_message(name)

    def _encode(self, p: Param) -> float:
        if self._bytewise_ints and p.type == PARAM_INT32:
            result: float = struct.unpack("<f", struct.pack("<i", int(p.value)))[0]
            return result
        return p.value

    def _decode(self, p: Param, wire: float) -> float:
        if self._bytewise_ints and p.type == PARAM_INT32:
            result: int = struct.unpack("<i", struct.pack("<f", wire))[0]
            return float(result)
        return wire


def _param_name(raw: str | bytes) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0]
