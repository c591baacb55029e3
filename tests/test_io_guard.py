"""The guard behind ``-m "not integration"`` (tests/io_guard.py): these tests carry no marker, so every
reach for the network or a child process must fail naming the test, while in-process pairs still work."""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import socket
import subprocess
import sys

import pytest

from tests.io_guard import UnmarkedIOError


def test_a_network_socket_is_refused_with_the_test_named(request: pytest.FixtureRequest) -> None:
    for family, kind in ((socket.AF_INET, socket.SOCK_DGRAM), (socket.AF_INET6, socket.SOCK_STREAM)):
        with pytest.raises(UnmarkedIOError, match="opened a network socket") as refused:
            socket.socket(family, kind)
        assert request.node.nodeid in str(refused.value)
        assert "pytest.mark.integration" in str(refused.value)
    with pytest.raises(UnmarkedIOError):
        socket.create_connection(("127.0.0.1", 9))


def test_every_way_of_starting_a_process_is_refused() -> None:
    with pytest.raises(UnmarkedIOError, match="started a process"):
        subprocess.run([sys.executable, "-c", "pass"], check=True)
    with pytest.raises(UnmarkedIOError):
        os.system("true")
    with pytest.raises(UnmarkedIOError):
        os.fork()
    spawned = multiprocessing.get_context("spawn").Process(target=print)
    with pytest.raises(UnmarkedIOError):
        spawned.start()


def test_in_process_pairs_still_work_but_not_a_unix_peer() -> None:
    left, right = socket.socketpair()
    with left, right:
        left.sendall(b"ping")
        assert right.recv(4) == b"ping"
        with pytest.raises(UnmarkedIOError, match=r"socket\.connect"):
            left.connect("/nonexistent")

    async def answer() -> int:
        await asyncio.sleep(0)
        return 42

    assert asyncio.run(answer()) == 42  # the event loop's self-pipe is a socketpair
