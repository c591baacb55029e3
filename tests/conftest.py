"""Fixtures and checks shared by the whole suite.

- ``sim`` / ``module_sim``: start the simulator (``sim_harness.loopback_sim``) for one test, or once for
  every test of a module that does not change its state; each is stopped when its scope ends.
- Time limits: every test has pytest-timeout's default (pyproject); tests not marked ``integration``
  start no process and so get a shorter one unless they carry their own ``timeout`` mark.
- Under ``-m "not integration"``, opening a network socket or starting a process fails the test with
  a message asking for the marker: the promise that the fast run touches neither is checked, not hoped.
"""

from __future__ import annotations

import socket
import subprocess
from collections.abc import Iterator
from contextlib import ExitStack
from typing import Any

import pytest

from tests.sim_harness import SimProcess, StartSim, loopback_sim

UNIT_TIMEOUT_S = 120.0  # a test that starts no process: only a hang takes this long, even under load


def _starter(stack: ExitStack) -> StartSim:
    def start(count: int, *args: str, gcs: bool = False, **options: Any) -> SimProcess:
        return stack.enter_context(loopback_sim(count, *args, gcs=gcs, **options))

    return start


@pytest.fixture
def sim() -> Iterator[StartSim]:
    """``sim(count, *args, gcs=False)``: a simulator for this test only (stopped after it)."""
    with ExitStack() as stack:
        yield _starter(stack)


@pytest.fixture(scope="module")
def module_sim() -> Iterator[StartSim]:
    """Like ``sim``, but the simulator is shared by every test of the module (stopped after the last)."""
    with ExitStack() as stack:
        yield _starter(stack)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("integration") is None and item.get_closest_marker("timeout") is None:
            item.add_marker(pytest.mark.timeout(UNIT_TIMEOUT_S))


# -- the "not integration" guard -------------------------------------------------------------------
_NETWORK = (socket.AF_INET, socket.AF_INET6)


class _NoNetworkSocket(socket.socket):
    def __init__(self, family: int = -1, *args: Any, **kwargs: Any) -> None:
        if family in _NETWORK or (family == -1 and not args and "fileno" not in kwargs):
            raise AssertionError("a test selected by -m 'not integration' opened a network socket: "
                                 "mark it (or its module) with pytest.mark.integration")
        super().__init__(family, *args, **kwargs)


class _NoProcess(subprocess.Popen):  # type: ignore[type-arg]
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        raise AssertionError("a test selected by -m 'not integration' started a process: "
                             "mark it (or its module) with pytest.mark.integration")


def _unit_run(config: pytest.Config) -> bool:
    return " ".join(str(config.option.markexpr).split()) == "not integration"


def pytest_configure(config: pytest.Config) -> None:
    if _unit_run(config):
        socket.socket = _NoNetworkSocket  # type: ignore[misc]
        subprocess.Popen = _NoProcess  # type: ignore[misc]
