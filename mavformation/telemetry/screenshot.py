"""Pictures of a recording as a person sees it, without a display: the native viewer, headless.

`one_shot` is exactly what a person runs (`rerun --headless FILE --window-size WxH --screenshot-to
PNG`), kept on loopback and a free port. `at_time` drives a headless viewer through
`rerun.experimental.ViewerClient` to a chosen moment, paused: the figures in
`missions/figures/` are made this way. Both need a Vulkan driver (Debian: mesa-vulkan-drivers, the
software lavapipe). `map_fraction` tells a rendered map from the viewer's welcome and error pages: the
map view's background colour (`layout.MAP_BACKGROUND`) covers a large part of a rendered screen and
none of theirs; `recording_open` and `error_page` judge a screen in the viewer's own layout.
"""

from __future__ import annotations

import os
import socket
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mavformation.errors import MavformationError
from mavformation.telemetry import layout
from mavformation.telemetry.targets import rerun_cli, stop_process

ERROR_BANNER = (56, 10, 25)  # rerun 0.41's error banner background
SELECTED_ROW = (24, 106, 221)  # rerun 0.41's highlight of the selected source
SETTLE_S = 6.0  # start-up toasts fade and the first frames render (software rasterizer)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _env() -> dict[str, str]:
    return dict(os.environ, RERUN_ANALYTICS="0")


def one_shot(files: str | Path | Sequence[str | Path], png: str | Path, *, size: str = "1600x900",
             timeout_s: float = 120.0) -> Path:
    """`rerun --headless FILES --screenshot-to PNG` (a recording, optionally its `.rbl`): the viewer
    opens them, renders a few frames and saves them (2x pixel density). MavformationError if it fails
    or writes nothing."""
    out = Path(png)
    out.unlink(missing_ok=True)
    paths = [files] if isinstance(files, str | Path) else list(files)
    cmd = [str(rerun_cli()), "--headless", *(str(Path(f).resolve()) for f in paths), "--bind", "127.0.0.1",
           "--port", str(_free_port()), "--window-size", size, "--screenshot-to", str(out.resolve())]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, env=_env(), check=False)
    if result.returncode != 0 or not out.is_file():
        tail = (result.stderr.strip().splitlines() or ["no output"])[-1][-300:]
        raise MavformationError(f"rerun --headless {paths[0]}: no screenshot "
                                f"(exit {result.returncode}: {tail})")
    return out


def pixels(png: str | Path) -> NDArray[np.int16]:
    from PIL import Image  # noqa: PLC0415 - matplotlib's dependency, the report extra

    with Image.open(png) as image:
        return np.asarray(image.convert("RGB"), dtype=np.int16)


def _share(rgb: NDArray[np.int16], colour: Sequence[int], tolerance: int) -> float:
    return float(np.mean(np.all(np.abs(rgb - np.asarray(colour, dtype=np.int16)) <= tolerance, axis=-1)))


def map_fraction(png: str | Path) -> float:
    """Share of the image in the map view's background colour (0 for the welcome or error page)."""
    return _share(pixels(png), layout.MAP_BACKGROUND, 2)


def recording_open(png: str | Path) -> bool:
    """A recording is open and selected in the viewer's source list (its blue highlight row), as on
    any page that shows one; the welcome and error pages select none."""
    return _share(pixels(png), SELECTED_ROW, 3) > 0.001


def error_page(png: str | Path) -> bool:
    """The viewer's "Failed to load ..." banner is on screen (its dark red, over a banner's area)."""
    return _share(pixels(png), ERROR_BANNER, 1) > 0.002


def at_time(files: str | Path | Sequence[str | Path], png: str | Path, time_s: float, *,
            size: str = "1600x900", timeout_s: float = 120.0) -> Path:
    """A screenshot of a recording (with its `.rbl`: the files are opened as `rerun FILES` does, which
    applies the layout) paused at vehicle time `time_s`, driven through the viewer's control API."""
    from rerun.experimental import ViewerClient  # noqa: PLC0415 - loads the viewer client

    out = Path(png).resolve()
    paths = [str(Path(f).resolve()) for f in ([files] if isinstance(files, str | Path) else files)]
    port = _free_port()
    viewer = subprocess.Popen([str(rerun_cli()), "--headless", *paths, "--bind", "127.0.0.1",
                               "--port", str(port),
                               "--window-size", size, "--hide-welcome-screen"],
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              env=_env())
    try:
        deadline = time.monotonic() + timeout_s
        client = None
        while client is None:
            try:
                client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
            except Exception:  # not listening yet: the viewer is still starting
                if time.monotonic() > deadline or viewer.poll() is not None:
                    raise MavformationError(f"rerun --headless did not start for {paths[0]}") from None
                time.sleep(0.5)
        while (state := client.get_state()).active_recording is None or state.loading:
            if time.monotonic() > deadline:
                raise MavformationError(f"rerun --headless: {paths[0]} still loading after {timeout_s:.0f} s")
            if not state.loading and state.recordings:  # the viewer stopped on the catalog's dataset page
                client.set_location(state.recordings[0].location)
            time.sleep(0.5)
        time.sleep(SETTLE_S)
        client.set_time(layout.TIME, duration=time_s, play_state="paused")
        time.sleep(2.0)
        out.unlink(missing_ok=True)
        client.save_screenshot(str(out))
        while not out.is_file() and time.monotonic() < deadline:
            time.sleep(0.2)
    finally:
        stop_process(viewer)
    if not out.is_file():
        raise MavformationError(f"rerun --headless: no screenshot of {paths[0]} at t = {time_s:g} s")
    return out
