"""Fixtures and checks shared by the whole suite.

- ``sim`` / ``module_sim``: start the simulator (``sim_harness.loopback_sim``) for one test, or once for
  every test of a module that does not change its state; each is stopped when its scope ends.
- Time limits: every test has pytest-timeout's default (pyproject); tests not marked ``integration``
  start no process and so get a shorter one unless they carry their own ``timeout`` mark.
- A test without the ``integration`` marker that opens a network socket or starts a process fails,
  naming itself (``io_guard``): ``-m "not integration"`` touching neither is checked, not hoped.
"""

from __future__ import annotations

from collections.abc import Generator, Iterator
from contextlib import ExitStack
from typing import Any

import pytest

from tests import io_guard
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


# -- the "not integration" guard (tests/io_guard.py) ---------------------------------------------
io_guard.install()
_io_fixtures: set[str] = set()  # fixtures whose setup opened a socket or started a process
_IO_BEFORE = pytest.StashKey[int]()  # the guard's IO count when the test started
_IDLE = "io_guard: marked integration, touched no socket and no process"  # a user property
_idle_marked: list[str] = []  # marked tests that did neither (collected where the run is reported)


@pytest.hookimpl(wrapper=True)
def pytest_fixture_setup(fixturedef: pytest.FixtureDef[Any]) -> Generator[None, object, object]:
    before = io_guard.GUARD.events
    try:
        return (yield)
    finally:
        if io_guard.GUARD.events > before:
            _io_fixtures.add(fixturedef.argname)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item: pytest.Item) -> Generator[None, object, object]:
    marked = item.get_closest_marker("integration") is not None
    item.stash[_IO_BEFORE] = io_guard.GUARD.events
    io_guard.GUARD.test = None if marked else item.nodeid
    try:
        return (yield)
    finally:
        io_guard.GUARD.test = None


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Generator[
        None, pytest.TestReport, pytest.TestReport]:
    report = yield
    # the verdict rides on the teardown report, so it reaches the controller under pytest-xdist too
    if call.when == "teardown" and item.get_closest_marker("integration") is not None:
        fixtures = getattr(item, "fixturenames", ())
        used = io_guard.GUARD.events > item.stash[_IO_BEFORE] or not _io_fixtures.isdisjoint(fixtures)
        if not used:
            report.user_properties.append((_IDLE, True))
    return report


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if report.when == "teardown" and any(name == _IDLE for name, _ in report.user_properties):
        _idle_marked.append(report.nodeid)


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if _idle_marked:
        terminalreporter.section("integration marker on tests that started no process and opened no socket")
        for nodeid in sorted(_idle_marked):
            terminalreporter.line(nodeid)
