"""The check behind ``-m "not integration"``: a test without the ``integration`` marker that opens a
network socket, binds or connects any socket, or starts a process fails with ``UnmarkedIOError`` naming
it. ``conftest.py`` arms the guard around every unmarked test, in every run, so a wrong marker fails
the full run too and the fast selection's promise (no process, no socket) holds by construction.

What stays allowed: in-process socket pairs (asyncio's self-pipe is an AF_UNIX socketpair), threads,
files. The hooks sit where Python creates sockets and children (``socket.socket``, ``_posixsubprocess``,
``os.fork``/``posix_spawn``/``system``); a native library opening its own socket is not seen.

For marked tests the guard only counts: a marked test that did neither (itself or through a fixture
it requests) is listed at the end of the run, as its marker keeps it out of the fast selection."""

from __future__ import annotations

import _posixsubprocess
import os
import socket
import subprocess
from collections.abc import Callable
from typing import Any

_NETWORK = (socket.AF_INET, socket.AF_INET6)


class UnmarkedIOError(AssertionError):
    """An unmarked test reached for a socket or a process."""


class _Guard:
    def __init__(self) -> None:
        self.test: str | None = None  # the unmarked test being run: its IO is refused
        self.events = 0  # IO seen so far, counted for marked tests and fixtures

    def touch(self, what: str) -> None:
        if self.test is not None:
            raise UnmarkedIOError(f"{self.test} {what} but is not marked integration: "
                             "mark it (or its module) with pytest.mark.integration")
        self.events += 1


GUARD = _Guard()


def _guarded(what: str, original: Callable[..., Any]) -> Callable[..., Any]:
    def call(*args: Any, **kwargs: Any) -> Any:
        GUARD.touch(what)
        return original(*args, **kwargs)

    return call


def _socket_init(original: Callable[..., None]) -> Callable[..., None]:
    def init(self: socket.socket, *args: Any, **kwargs: Any) -> None:
        original(self, *args, **kwargs)  # first: the family of a socket made from a file descriptor
        if self.family in _NETWORK:
            try:
                GUARD.touch("opened a network socket")
            except UnmarkedIOError:
                self.close()
                raise

    return init


def _socket_call(what: str, original: Callable[..., Any]) -> Callable[..., Any]:
    def call(self: socket.socket, *args: Any, **kwargs: Any) -> Any:
        GUARD.touch(what)
        return original(self, *args, **kwargs)

    return call


def install() -> None:
    """Put the hooks in place (once per test process); they are inert until a test is guarded."""
    sock: Any = socket.socket
    sock.__init__ = _socket_init(sock.__init__)
    for name in ("bind", "connect", "connect_ex"):
        setattr(sock, name, _socket_call(f"called socket.{name}", getattr(sock, name)))
    spawn = "started a process"
    # subprocess (and so asyncio's) forks through its own reference; multiprocessing's spawn through
    # the module's; the fork start method and os.system through os
    sub: Any = subprocess
    sub._fork_exec = _guarded(spawn, sub._fork_exec)
    posix: Any = _posixsubprocess
    posix.fork_exec = _guarded(spawn, posix.fork_exec)
    for name in ("fork", "forkpty", "posix_spawn", "posix_spawnp", "system"):
        setattr(os, name, _guarded(spawn, getattr(os, name)))
