"""The stderr progress bar: quiet off a terminal except one final line; redraws on a terminal."""

from __future__ import annotations

import io

from mavformation.progress import Progress


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_not_a_tty_prints_only_the_final_line() -> None:
    out = io.StringIO()
    with Progress(3, "work", stream=out) as bar:
        for _ in range(3):
            bar.advance()
        assert out.getvalue() == ""
    lines = out.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("work [") and "3/3" in lines[0]


def test_a_tty_redraws_in_place_and_ends_with_a_newline() -> None:
    out = _Tty()
    bar = Progress(2, "work", stream=out)
    bar.advance()
    bar.advance()
    bar.close()
    bar.close()  # idempotent
    text = out.getvalue()
    assert text.count("\n") == 1 and text.endswith("\n") and "\r" in text
    assert "2/2" in text.splitlines()[-1]
