"""Progress of the long commands (prom, bench, stability, validate, sweep,
drawer) on stderr.

On a terminal a single status line is rewritten in place: the latest step
(``status(text)``) or a counter (``status.count(done, total, what)``), with
the time so far.  Off a terminal (a log, a pipe, a test) and with --quiet
nothing of it is written.  ``status.note(text)`` is a line that stays, such
as what a command starts and its summary at the end: written on a terminal
and off it, not with --quiet.
"""

from __future__ import annotations

import shutil
import sys
import time
from typing import TextIO


class Status:
    def __init__(self, quiet: bool = False, stream: TextIO | None = None):
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.live = not quiet and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.start = time.perf_counter()
        self.shown = False

    def _show(self, text: str) -> None:
        if not self.live:
            return
        width = shutil.get_terminal_size((100, 24)).columns
        line = f"[{time.perf_counter() - self.start:5.0f} s] {text}"
        self.stream.write("\r\x1b[K" + line[: width - 1])
        self.stream.flush()
        self.shown = True

    def __call__(self, text: str) -> None:
        """A step of the work (the library functions' ``progress(text)``)."""
        self._show(text.strip())

    def count(self, done: int, total: int, what: str = "", detail: str = "") -> None:
        """done of total (poses, samples), with a bar and a detail after it."""
        frac = done / total if total else 1.0
        bar = "#" * int(20 * frac)
        self._show(f"{what} {done}/{total} [{bar:<20}] {100 * frac:3.0f}%  {detail}")

    def clear(self) -> None:
        """Takes the status line away (before other output)."""
        if self.shown:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
            self.shown = False

    def note(self, text: str) -> None:
        """A line that stays (not with --quiet)."""
        if self.quiet:
            return
        self.clear()
        print(text, file=self.stream, flush=True)
