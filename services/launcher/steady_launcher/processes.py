"""Starting and stopping Steady's processes as children of the launcher.

Each child is a fresh interpreter (`python -m ...`, the equivalent of multiprocessing's spawn: Zenoh
sessions are not fork-safe) in its own session, so a Ctrl-C in the terminal reaches only the launcher,
which then stops the children in order: actors first (they flush their queues), then the learner
(it writes its final checkpoint). Whatever has not exited by its deadline is killed.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

log = logging.getLogger(__name__)


@dataclass
class Child:
    """One started process and where its output goes."""

    name: str
    process: subprocess.Popen[bytes]
    log_path: Path
    _log_file: IO[bytes] | None = field(default=None, repr=False)

    @property
    def returncode(self) -> int | None:
        return self.process.poll()

    def interrupt(self) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)

    def close_log(self) -> None:
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None


def start(
    name: str, module: str, args: list[str], log_dir: Path, extra_env: dict[str, str] | None = None
) -> Child:
    """Run `python -m module args...` with output to log_dir/name.log."""
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{name}.log"
    log_file = open(log_path, "wb")  # noqa: SIM115 - closed by Child.close_log
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **(extra_env or {})}
    process = subprocess.Popen(
        [sys.executable, "-m", module, *args],
        stdout=log_file,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        start_new_session=True,
        env=env,
    )
    return Child(name=name, process=process, log_path=log_path, _log_file=log_file)


def stop_all(groups: list[list[Child]], *, timeout_s: float) -> None:
    """Interrupt each group in turn and wait for it; kill what outlives `timeout_s` per group."""
    for group in groups:
        for child in group:
            child.interrupt()
        deadline = time.monotonic() + timeout_s
        for child in group:
            remaining = max(0.0, deadline - time.monotonic())
            try:
                child.process.wait(timeout=remaining)
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop within %.0f s: killing it", child.name, timeout_s)
                child.process.kill()
                child.process.wait()
            child.close_log()


def tail(path: Path, lines: int = 15) -> str:
    """The last lines of a child's log, for error messages."""
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""
