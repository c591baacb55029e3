"""A tiny stderr progress bar for long CLI and benchmark loops (no dependencies).

On a terminal it redraws one line (at most ~10 times a second); otherwise it stays quiet and prints a
single final line on `close()`, so logs and CI output are not flooded.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

_WIDTH = 30
_REDRAW_S = 0.1


class Progress:
    """`Progress(total, label)`; call `advance()` per finished item and `close()` at the end."""

    def __init__(self, total: int, label: str, stream: TextIO | None = None) -> None:
        self.total = max(0, int(total))
        self.label = label
        self.done = 0
        self._stream = sys.stderr if stream is None else stream
        self._tty = bool(getattr(self._stream, "isatty", lambda: False)())
        self._t0 = time.perf_counter()
        self._last_draw = -1.0
        self._closed = False

    def advance(self, n: int = 1) -> None:
        self.done = min(self.total, self.done + n) if self.total else self.done + n
        now = time.perf_counter()
        if self._tty and (now - self._last_draw >= _REDRAW_S or self.done == self.total):
            self._last_draw = now
            self._stream.write("\r" + self._line(now))
            self._stream.flush()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        line = self._line(time.perf_counter())
        self._stream.write(("\r" + line + "\n") if self._tty else (line + "\n"))
        self._stream.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _line(self, now: float) -> str:
        elapsed = now - self._t0
        if self.total:
            filled = round(_WIDTH * self.done / self.total)
            bar = "#" * filled + "." * (_WIDTH - filled)
            # the ETA assumes the remaining items take as long as the finished ones did on average
            left = self.total - self.done
            eta = f" ETA {elapsed / self.done * left:6.1f} s" if self.done and left else ""
            return f"{self.label} [{bar}] {self.done}/{self.total} {elapsed:6.1f} s{eta}"
        return f"{self.label} {self.done} {elapsed:6.1f} s"


class StatusLine:
    """A progress callback for the pure core: quiet for the first `after_s`, then its latest line on
    stderr (redrawn in place on a terminal, else at most one line per `every_s`); `close()` ends it."""

    def __init__(self, after_s: float = 1.0, every_s: float = 1.0, stream: TextIO | None = None) -> None:
        self._stream = sys.stderr if stream is None else stream
        self._tty = bool(getattr(self._stream, "isatty", lambda: False)())
        self._after_s, self._every_s = after_s, every_s
        self._t0 = time.perf_counter()
        self._last = float("-inf")
        self._drawn = False

    def __call__(self, line: str) -> None:
        now = time.perf_counter()
        elapsed = now - self._t0
        if elapsed < self._after_s or now - self._last < (_REDRAW_S if self._tty else self._every_s):
            return
        self._last = now
        text = f"{line}  [{elapsed:.1f} s]"
        self._stream.write(f"\r{text}\x1b[K" if self._tty else text + "\n")
        self._stream.flush()
        self._drawn = True

    def close(self) -> None:
        if self._drawn and self._tty:
            self._stream.write("\n")
            self._stream.flush()
        self._drawn = False

    def __enter__(self) -> StatusLine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
