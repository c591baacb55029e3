"""`mavformation keys new FILE` / `keys push FILE --connect ... --sysids ...`: the fleet's signing key.

`new` writes 32 random bytes as 64 hex characters, mode 0600 (a key readable by group or others is
refused wherever a key is read). `push` sends SETUP_SIGNING with the key to every vehicle and proves
each link with a signed round trip; then fly with `--signing-key FILE`.
"""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path
from typing import Any

from mavformation.errors import MavformationError


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("keys", help="MAVLink 2 signing keys: create one, push it to the vehicles",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    new = actions.add_parser("new", help="write a fresh key file (mode 0600)")
    new.add_argument("file", type=Path)
    new.set_defaults(handler=_new)
    push = actions.add_parser("push", help="SETUP_SIGNING to every vehicle, then a signed round trip")
    push.add_argument("file", type=Path)
    push.add_argument("--connect", required=True, metavar="ENDPOINTS",
                      help="the vehicles: a template such as 'udpin://0.0.0.0:{14540+i}' or a list")
    push.add_argument("--sysids", required=True, type=_sysids, metavar="LIST",
                      help="the vehicles' system ids, comma-separated (one per endpoint)")
    push.add_argument("--timeout", type=float, default=10.0, metavar="S", help="discovery timeout (s)")
    push.set_defaults(handler=_push)


def _sysids(text: str) -> list[int]:
    try:
        return [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def _new(args: argparse.Namespace) -> int:
    from mavformation.bridge.signing import new_key_file  # noqa: PLC0415 - loads pymavlink

    new_key_file(args.file)
    print(f"wrote a new signing key to {args.file} (mode 0600)")
    return 0


def _push(args: argparse.Namespace) -> int:
    from mavformation.bridge.provision import push_key  # noqa: PLC0415
    from mavformation.bridge.signing import SigningKey  # noqa: PLC0415

    key = SigningKey.from_file(args.file)
    try:
        lines = asyncio.run(push_key(key, args.connect, args.sysids, timeout_s=args.timeout))
    except ValueError as exc:
        raise MavformationError(f"keys push: {exc}") from exc
    print("\n".join(lines))
    return 0
