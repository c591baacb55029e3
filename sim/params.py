"""The parameter store of one simulated vehicle and the two wire encodings of integer parameters.

PARAM_VALUE/PARAM_SET carry every value in a float field. PX4 puts an INT32's *bytes* in that field
(bytewise encoding, ``struct.pack('<i')`` read back as ``'<f'``); ArduPilot *casts* the integer to float
(C-cast). Clients pick one from HEARTBEAT.autopilot, so the flavour chooses the encoding here.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from .wire import mavlink

FLOAT_TYPE = mavlink.MAV_PARAM_TYPE_REAL32
INT_TYPES = frozenset(
    getattr(mavlink, f"MAV_PARAM_TYPE_{name}")
    for name in ("INT8", "UINT8", "INT16", "UINT16", "INT32", "UINT32")
)


class ParamEncoding(Enum):
    """How an integer parameter travels in PARAM_VALUE.param_value."""

    BYTEWISE = "bytewise"  # PX4
    C_CAST = "c_cast"  # ArduPilot


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter's definition: name (<= 16 chars), MAV_PARAM_TYPE, default value, allowed range."""

    name: str
    param_type: int
    default: float
    minimum: float = -math.inf
    maximum: float = math.inf

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= 16:
            raise ValueError(f"parameter name must be 1..16 characters: {self.name!r}")
        if self.param_type != FLOAT_TYPE and self.param_type not in INT_TYPES:
            raise ValueError(f"parameter {self.name}: unsupported type {self.param_type}")


def encode(value: float, param_type: int, encoding: ParamEncoding) -> float:
    """The float that carries ``value`` on the wire."""
    if param_type == FLOAT_TYPE or encoding is ParamEncoding.C_CAST:
        return float(value)
    encoded: float = struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return encoded


def decode(wire_value: float, param_type: int, encoding: ParamEncoding) -> float:
    """The value carried by a PARAM_SET float of the given (declared) type."""
    if param_type == FLOAT_TYPE or encoding is ParamEncoding.C_CAST:
        return float(wire_value)
    decoded: int = struct.unpack("<i", struct.pack("<f", wire_value))[0]
    return float(decoded)


class ParamStore:
    """Ordered parameters of one vehicle; values are floats (integers held exactly)."""

    def __init__(
        self, specs: Iterable[ParamSpec], encoding: ParamEncoding, overrides: dict[str, float] | None = None
    ) -> None:
        self._specs = list(specs)
        self._index = {spec.name: k for k, spec in enumerate(self._specs)}
        if len(self._index) != len(self._specs):
            raise ValueError("duplicate parameter names")
        self._values = [spec.default for spec in self._specs]
        self.encoding = encoding
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __len__(self) -> int:
        return len(self._specs)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> float:
        return self._values[self._index[name]]

    def index_of(self, name: str) -> int:
        return self._index[name]

    def spec(self, index: int) -> ParamSpec:
        return self._specs[index]

    def value(self, index: int) -> float:
        return self._values[index]

    def set(self, name: str, value: float) -> float:
        """Store a value (integers truncated toward zero); raises KeyError/ValueError on a bad name/value."""
        if name not in self._index:
            raise KeyError(f"unknown parameter {name!r}")
        k = self._index[name]
        spec = self._specs[k]
        if not math.isfinite(value) or not spec.minimum <= value <= spec.maximum:
            raise ValueError(f"parameter {name}: {value} outside [{spec.minimum}, {spec.maximum}]")
        stored = float(int(value)) if self._specs[k].param_type in INT_TYPES else float(value)
        self._values[k] = stored
        return stored

    def wire_value(self, index: int) -> float:
        spec = self._specs[index]
        return encode(self._values[index], spec.param_type, self.encoding)


@dataclass(slots=True)
class ParamAnswer:
    """What the parameter protocol answers: replies to the asking link, an echo for every link, a problem."""

    replies: list[Any] = field(default_factory=list)
    changed: Any | None = None
    problem: str = ""


def param_value_message(store: ParamStore, index: int) -> Any:
    spec = store.spec(index)
    return mavlink.MAVLink_param_value_message(
        spec.name.encode(), store.wire_value(index), spec.param_type, len(store), index
    )


def param_protocol(store: ParamStore, msg: Any, kind: str) -> ParamAnswer:
    """PARAM_REQUEST_LIST / PARAM_REQUEST_READ (by name or index) / PARAM_SET (applied, then echoed)."""
    if kind == "PARAM_REQUEST_LIST":
        return ParamAnswer([param_value_message(store, k) for k in range(len(store))])
    raw = msg.param_id
    name = (raw if isinstance(raw, str) else raw.decode(errors="replace")).rstrip("\x00")
    if kind == "PARAM_REQUEST_READ":
        index = int(msg.param_index)
        if index < 0:
            index = store.index_of(name) if name in store else len(store)
        if index >= len(store):
            return ParamAnswer(problem="unknown_param")
        return ParamAnswer([param_value_message(store, index)])
    if name not in store:
        return ParamAnswer(problem="unknown_param")
    k = store.index_of(name)
    try:
        store.set(name, decode(float(msg.param_value), store.spec(k).param_type, store.encoding))
    except ValueError:  # refused: PX4 answers with the value it kept
        return ParamAnswer(changed=param_value_message(store, k), problem="bad_param_value")
    return ParamAnswer(changed=param_value_message(store, k))
