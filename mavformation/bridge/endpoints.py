"""Connection URLs of vehicle links, and templates that expand to one URL per vehicle.

Schemes (MAVSDK's spelling, docs/mavlink.md §1): `udpin://HOST:PORT` (we listen and answer whoever sent),
`udpout://HOST:PORT` (we send first, to a fixed remote), `tcpout://HOST:PORT` (TCP client, e.g.
ArduPilot SITL SERIAL0 on 5760 + 10 i), `serial:///dev/ttyUSB0?baud=57600` (a telemetry radio or an
autopilot's USB port; the baud rate defaults to 57600, the SiK radios' rate). A template holds `{expr}`
fields in the integer `i`, such as
`udpin://0.0.0.0:{14540+i}` or `tcpout://127.0.0.1:{5760+10*i}`.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

Scheme = Literal["udpin", "udpout", "tcpout", "serial"]
SCHEMES: tuple[Scheme, ...] = ("udpin", "udpout", "tcpout", "serial")
DEFAULT_BAUD = 57600

_URL = re.compile(r"^(?P<scheme>[a-z]+)://(?P<host>[^:/]+):(?P<port>\d+)$")
_SERIAL = re.compile(r"^serial://(?P<device>/[^?]+)(\?baud=(?P<baud>\d+))?$")
_FIELD = re.compile(r"\{([^{}]*)\}")


@dataclass(frozen=True, slots=True)
class Endpoint:
    """One parsed connection URL. For `serial`, `host` is the device path and `port` the baud rate."""

    scheme: Scheme
    host: str
    port: int

    @classmethod
    def parse(cls, url: str) -> Endpoint:
        if url.strip().startswith("serial:"):
            serial = _SERIAL.match(url.strip())
            if serial is None or int(serial["baud"] or DEFAULT_BAUD) <= 0:
                raise ValueError(f"endpoint {url!r}: expected serial:///DEVICE[?baud=N], e.g. "
                                 f"serial:///dev/ttyUSB0?baud=57600")
            return cls("serial", serial["device"], int(serial["baud"] or DEFAULT_BAUD))
        match = _URL.match(url.strip())
        if match is None:
            raise ValueError(f"endpoint {url!r}: expected SCHEME://HOST:PORT with SCHEME in {SCHEMES}")
        scheme, host, port = match["scheme"], match["host"], int(match["port"])
        if scheme not in SCHEMES:
            raise ValueError(f"endpoint {url!r}: unknown scheme {scheme!r}; use one of {SCHEMES}")
        if not 0 <= port < 65536 or (port == 0 and scheme != "udpin"):
            # udpin on port 0 binds an ephemeral port (tests read it back from the link)
            raise ValueError(f"endpoint {url!r}: port {port} out of range 1..65535")
        if scheme != "udpin" and host == "0.0.0.0":
            raise ValueError(f"endpoint {url!r}: cannot send to 0.0.0.0; name the remote host")
        return cls(scheme, host, port)

    @property
    def url(self) -> str:
        if self.scheme == "serial":
            return f"serial://{self.host}?baud={self.port}"
        return f"{self.scheme}://{self.host}:{self.port}"


def _eval_index_expr(expr: str, i: int, template: str) -> int:
    """Evaluate an integer expression over `i` made of literals, + - * // and parentheses only."""
    try:
        tree = ast.parse(expr.strip(), mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"endpoint template {template!r}: bad field {{{expr}}}") from exc

    def ev(node: ast.AST) -> int:
        if isinstance(node, ast.Expression):
            return ev(node.body)
        if isinstance(node, ast.Constant) and type(node.value) is int:
            return node.value
        if isinstance(node, ast.Name) and node.id == "i":
            return i
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return -ev(node.operand)
        if isinstance(node, ast.BinOp):
            left, right = ev(node.left), ev(node.right)
            if isinstance(node.op, ast.Add):
                return left + right
            if isinstance(node.op, ast.Sub):
                return left - right
            if isinstance(node.op, ast.Mult):
                return left * right
            if isinstance(node.op, ast.FloorDiv) and right != 0:
                return left // right
        raise ValueError(
            f"endpoint template {template!r}: field {{{expr}}} may only use i, integers, + - * //"
        )

    return ev(tree)


def _expand_one(template: str, i: int) -> str:
    return _FIELD.sub(lambda m: str(_eval_index_expr(m[1], i, template)), template)


def expand_endpoints(spec: str | Sequence[str], count: int, *, repeats: bool = False) -> list[Endpoint]:
    """`count` endpoints from a template (fields in `i` for i in range(count)) or from an explicit list.

    A string without fields is one endpoint and is only valid for count == 1; a comma-separated string
    is treated as a list. `repeats`: the same endpoint may serve several vehicles (a shared radio).
    """
    if count <= 0:
        raise ValueError(f"endpoint count must be >= 1, got {count}")
    if isinstance(spec, str):
        if "{" in spec:
            urls = [_expand_one(spec, i) for i in range(count)]
        else:
            urls = [part for part in (p.strip() for p in spec.split(",")) if part]
    else:
        urls = list(spec)
    if len(urls) != count:
        raise ValueError(f"endpoints: {len(urls)} given for {count} vehicles ({spec!r})")
    endpoints = [Endpoint.parse(u) for u in urls]
    if repeats:
        return endpoints
    seen: set[tuple[str, int]] = set()
    for ep in endpoints:
        key = (ep.scheme, ep.port) if ep.scheme == "udpin" else (ep.host, ep.port)
        if key in seen:
            raise ValueError(f"endpoints: {ep.url} appears twice")
        seen.add(key)
    return endpoints
