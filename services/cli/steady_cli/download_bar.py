"""A download progress bar on stderr: redrawn in place on a terminal, one closing line otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO

from steady_cli.tables import show_bytes

WIDTH = 30


class ProgressBar:
    """Callable as a :data:`steady_cli.client.Progress`; call :meth:`finish` once the download is done."""

    def __init__(self, label: str, stream: TextIO | None = None, *, interval_s: float = 0.1) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.live = self.stream.isatty()
        self.interval_s = interval_s
        self.start = time.monotonic()
        self.done = 0
        self.total: int | None = None
        self._drawn_at = 0.0

    def __call__(self, done: int, total: int | None) -> None:
        self.done, self.total = done, total
        now = time.monotonic()
        if self.live and (now - self._drawn_at >= self.interval_s or (total is not None and done >= total)):
            self._drawn_at = now
            self.stream.write("\r" + self.line() + "\x1b[K")
            self.stream.flush()

    def line(self) -> str:
        elapsed = max(time.monotonic() - self.start, 1e-9)
        rate = f"{show_bytes(self.done / elapsed)}/s"
        if self.total:
            fraction = min(self.done / self.total, 1.0)
            filled = round(fraction * WIDTH)
            bar = "#" * filled + "." * (WIDTH - filled)
            amount = f"{show_bytes(self.done)} / {show_bytes(self.total)}"
            return f"{self.label} [{bar}] {fraction:4.0%}  {amount}  {rate}"
        return f"{self.label} {show_bytes(self.done)}  {rate}"

    def finish(self) -> None:
        """Leave the final state on its own line."""
        self.stream.write(("\r" + self.line() + "\x1b[K\n") if self.live else self.line() + "\n")
        self.stream.flush()
