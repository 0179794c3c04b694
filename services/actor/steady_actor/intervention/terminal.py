"""A source typed at the terminal: ``--intervene terminal``.

A reader thread takes lines from standard input while the control loop runs; the loop only reads
the latest command (it never waits for a line):

- ``A1 A2 ... An`` (one number per action dim, env units): take over, commanding that action at every
  step until the next line;
- ``t``: take over, commanding the last action typed (the middle of the action range before any);
- ``r`` or an empty line: release, the policy acts again.

A line it cannot read is answered on standard error with what was wrong, and changes nothing. At the
end of input the policy acts again.
"""

from __future__ import annotations

import sys
import threading
from typing import TextIO

import numpy as np

HELP = (
    "intervention (terminal): type {n} number(s) in [{low}, {high}] to command the robot, "
    "'t' to take over with the last command, 'r' or Enter to release it to the policy"
)


class TerminalSource:
    """Commands read from `stream` (standard input by default) by a daemon thread."""

    name = "terminal"

    def __init__(
        self,
        low: np.ndarray,
        high: np.ndarray,
        stream: TextIO | None = None,
        out: TextIO | None = None,
    ) -> None:
        self.low = np.asarray(low, dtype=np.float32)
        self.high = np.asarray(high, dtype=np.float32)
        self._stream = stream if stream is not None else sys.stdin
        self._out = out if out is not None else sys.stderr
        self._last = ((self.low + self.high) / 2).astype(np.float32)
        self._held: np.ndarray | None = None  # replaced whole, never mutated: the loop reads it as is
        self.lines_refused = 0
        self.done = threading.Event()
        """Set at the end of input."""
        self._say(HELP.format(n=self.low.size, low=self.low.tolist(), high=self.high.tolist()))
        self._thread = threading.Thread(target=self._read, name="intervention-terminal", daemon=True)
        self._thread.start()

    def action(self, obs: np.ndarray, step: int) -> np.ndarray | None:
        return self._held

    def close(self) -> None:
        """Nothing to wait for: the reader is a daemon thread blocked on input."""

    def _say(self, text: str) -> None:
        print(text, file=self._out, flush=True)

    def _read(self) -> None:
        try:
            for line in self._stream:
                self.command(line)
        except (OSError, ValueError):  # input closed under the reader
            pass
        self._held = None
        self.done.set()

    def command(self, line: str) -> None:
        """Apply one typed line (see the module docstring)."""
        text = line.strip()
        if text in ("", "r"):
            if self._held is not None:
                self._say("intervention: released to the policy")
            self._held = None
            return
        if text == "t":
            self._held = self._last
            self._say(f"intervention: took over with {self._last.tolist()}")
            return
        try:
            values = np.array([float(v) for v in text.replace(",", " ").split()], dtype=np.float32)
        except ValueError:
            self._refuse(f"{text[:40]!r} is not a list of numbers")
            return
        if values.size != self.low.size:
            self._refuse(f"{values.size} number(s) typed, the action has {self.low.size}")
            return
        if not np.isfinite(values).all():
            self._refuse("every number must be finite")
            return
        self._last = self._held = np.clip(values, self.low, self.high).reshape(self.low.shape)
        self._say(f"intervention: commanding {self._last.tolist()}")

    def _refuse(self, why: str) -> None:
        self.lines_refused += 1
        self._say(f"intervention: line ignored: {why}")
