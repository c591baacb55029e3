"""A recording opened the way a person opens it, and looked at: the native viewer's one-shot headless
screenshot (`rerun --headless FILE --screenshot-to PNG`, software Vulkan) of a live `flight.rrd`, and
`--rerun serve`'s web viewer in headless Debian chromium while the sink is still logging.

"Rendered" means the map view's background covers a large part of the picture; the viewer's welcome
page and its "Failed to load ... Data source finished without loading a recording" page have none.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from mavformation.telemetry.rerun_sink import RerunSink
from mavformation.telemetry.screenshot import at_time, error_page, map_fraction, one_shot, recording_open
from mavformation.telemetry.stream import blueprint_path
from mavformation.telemetry.targets import RerunTarget, open_rerun
from mavformation.telemetry.webview import node_modules, watch
from tests.telemetry_cases import SYSIDS, read_rows, scripted_flight

pytestmark = pytest.mark.integration

RENDERED = 0.15  # the map's background: about half of a 1600x900 screen when rendered, 0 otherwise
OPENS = 3  # the catalog race failed 4 of 5 opens of a file with three blueprint stores, 3 of 6 with one


@pytest.fixture(scope="module")
def live_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("viewer") / "flight.rrd"
    rec = open_rerun(RerunTarget("save", str(path)), recording_id="viewer-live")
    assert rec is not None
    scripted_flight(RerunSink(rec, flush_every_ticks=7, compact_path=path))  # finished on close
    return path


def test_a_live_recording_opens_with_its_layout_in_the_headless_viewer(live_file: Path,
                                                                      tmp_path: Path) -> None:
    """`rerun --headless flight.rrd flight.rbl`, paused mid-flight: the map of the layout. (Given both
    files, the viewer now and then stops on the catalog's dataset page; `at_time` then opens the
    recording, as a person clicks it.)"""
    shot = at_time([live_file, blueprint_path(live_file)], tmp_path / "layout.png", 1.5, size="1200x700")
    assert map_fraction(shot) > RENDERED, "the viewer shows no map with the layout"


def test_a_live_recording_alone_opens_in_the_headless_viewer(live_file: Path, tmp_path: Path) -> None:
    """`rerun --headless flight.rrd --screenshot-to` (a person with the file only, or drag-and-drop):
    the viewer's own layout of the recording, never the error page."""
    for k in range(OPENS):
        shot = one_shot(live_file, tmp_path / f"alone{k}.png", size="1200x700")
        assert not error_page(shot), f"open {k + 1}: the error page"
        assert recording_open(shot), f"open {k + 1}: no recording open (welcome page?)"


def test_the_checks_tell_a_page_without_the_flight(tmp_path: Path) -> None:
    """The map check itself: a recording without the map does not pass for one."""
    import rerun as rr

    path = tmp_path / "nothing.rrd"
    rec = rr.RecordingStream("mavformation", recording_id="no-map")
    rec.save(str(path))
    rec.log("note", rr.TextLog("no map here"))
    rec.disconnect()
    shot = one_shot(path, tmp_path / "nothing.png", size="1200x700")
    assert map_fraction(shot) < 0.01 and recording_open(shot) and not error_page(shot)


def test_serve_shows_the_live_flight_in_a_browser(tmp_path: Path) -> None:
    """`--rerun serve`: the printed http://127.0.0.1 URL opens the web viewer on the flight while it is
    being logged (a child process keeps logging ticks through the flight's recorders), and headless
    chromium shows the map and the vehicles on it; the complete recording is saved beside it."""
    assert node_modules() is not None, "playwright-core is installed by .ci/system-deps (.ci/node)"
    assert shutil.which("chromium") and shutil.which("node"), "chromium and node: .ci/system-deps"
    script = Path(__file__).with_name("serving_flight.py")
    rrd = tmp_path / "flight.rrd"
    flight = subprocess.Popen([sys.executable, str(script), str(rrd)], stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, env={**os.environ, "RERUN_ANALYTICS": "0"})
    try:
        assert flight.stdout is not None
        url = ""
        for line in flight.stdout:
            if "watch it in a browser at " in line:
                url = line.split("watch it in a browser at ", 1)[1].strip()
                break
        assert url.startswith("http://127.0.0.1:"), url
        # a shot every 5 s for 120 s (wasm on SwiftShader: at a load of 10-15 the map came 30-57 s
        # after opening, the page's main thread busy for tens of seconds, and a shot itself took
        # seconds): the bounds only catch a page that never shows them (`bench viewer` times it)
        watched = watch(url, tmp_path / "web", SYSIDS, total_s=120.0, step_s=5.0)
        assert flight.poll() is None  # the flight was still being logged when the pages were shot
        assert watched.map is not None, f"the web viewer showed no map in {len(watched.shots)} shots"
        assert watched.vehicles is not None, "the web viewer showed the map but no vehicles on it"
        print(f"web viewer: the map after {watched.map:.0f} s, the vehicles after {watched.vehicles:.0f} s")
    finally:
        flight.send_signal(signal.SIGINT)
        try:
            flight.wait(timeout=30)
        except subprocess.TimeoutExpired:
            flight.kill()
            flight.wait()
    # the served view is the light one; the file has every tick's positions
    t, _ = read_rows(rrd, f"/world/uav/{SYSIDS[0]}/pos", "Points2D:positions")
    assert t.size > 20
