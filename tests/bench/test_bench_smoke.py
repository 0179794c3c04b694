"""Every benchmark in bench/ still runs: each one's `--smoke` mode, in a subprocess, on a tiny budget.

The benchmarks are found from the folder, so a new script without a smoke mode fails here: every
non-underscore `bench/*.py` (except the helper modules named in HELPERS) and every package under
bench/ with a `__main__.py` (run as `python -m bench.NAME`). A smoke run must exit 0, say first that it
is a smoke run and print its figures as one `SMOKE FIGURES <name> {json}` line with at least one
finite number (bench/_smoke.py: `banner`, `figures`). Its files go to a temporary folder
(TMPDIR is a temporary folder of its own), not bench/results/. Each run is a test of its own, so that
`pytest -n` (the Makefile's `make test`) spreads them over its workers.
"""

from __future__ import annotations

import ast
import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

pytestmark = pytest.mark.process

REPO = Path(__file__).resolve().parents[2]
BENCH = REPO / "bench"
HELPERS = {
    "realtime_env.py": "the real-time env the wall-clock benchmark's actor loads (`realtime_env:make`)",
}
"""Non-underscore modules of bench/ that are not benchmarks, and what they are."""
TIMEOUT_S = 300.0
"""Per smoke run; they take seconds to half a minute on 2 busy cores (mostly interpreter and torch starts)."""


def benchmarks() -> list[tuple[str, list[str]]]:
    """(name, python argv) of every benchmark found in bench/."""
    scripts = sorted(p for p in BENCH.glob("*.py") if not p.name.startswith("_") and p.name not in HELPERS)
    packages = sorted(p.parent for p in BENCH.glob("*/__main__.py"))
    return [(p.stem, [str(p)]) for p in scripts] + [(p.name, ["-m", f"bench.{p.name}"]) for p in packages]


def _has_main_guard(path: Path) -> bool:
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.If) and "__main__" in ast.unparse(node.test):
            return True
    return False


def _finite(value: Any) -> int:
    if isinstance(value, bool):
        return 0
    if isinstance(value, int | float):
        return int(math.isfinite(value))
    if isinstance(value, dict):
        return sum(_finite(v) for v in value.values())
    if isinstance(value, list):
        return sum(_finite(v) for v in value)
    return 0


def test_the_benchmarks_are_found() -> None:
    names = {name for name, _ in benchmarks()}
    assert {"transport", "chaos", "codec", "smoothness"} <= names
    for helper in HELPERS:
        path = BENCH / helper
        assert path.exists(), f"HELPERS names {helper}, which is gone"
        assert not _has_main_guard(path), f"{helper} has a __main__ block: it is a benchmark now"


@dataclass(frozen=True)
class SmokeRun:
    rc: int | None
    """The exit status; None: it ran past TIMEOUT_S and was stopped."""
    output: str
    took_s: float


def _run(argv: list[str], tmp_path: Path) -> SmokeRun:
    """Run python argv... --smoke; on timeout interrupt it (its cleanup stops its children), then kill."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("STEADY_ZENOH_")}  # no login handed on
    env.update(TMPDIR=str(tmp_path), PYTHONUNBUFFERED="1")
    log = tmp_path / "output.log"
    started = time.monotonic()
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [sys.executable, *argv, "--smoke"],
            cwd=str(REPO),
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )
        rc: int | None
        try:
            rc = proc.wait(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            rc = None
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    return SmokeRun(rc, log.read_text(errors="replace"), time.monotonic() - started)


@pytest.mark.timeout(TIMEOUT_S + 90)  # _run's own limit, its interrupt's 60 s, and the checks
@pytest.mark.parametrize(("name", "argv"), benchmarks(), ids=[name for name, _ in benchmarks()])
def test_smoke_mode_runs_and_prints_its_figures(name: str, argv: list[str], tmp_path: Path) -> None:
    run = _run(argv, tmp_path)
    output = run.output
    tail = output[-4000:]
    assert run.rc is not None, f"{argv} --smoke ran past {TIMEOUT_S:.0f} s:\n{tail}"
    assert run.rc == 0, f"{name} --smoke exited {run.rc} after {run.took_s:.0f} s:\n{tail}"
    lines = output.splitlines()
    banner = next((i for i, line in enumerate(lines) if line.startswith("SMOKE RUN of ")), None)
    assert banner is not None, f"{name} --smoke did not say it is a smoke run:\n{tail}"
    figures = [i for i, line in enumerate(lines) if line.startswith(f"SMOKE FIGURES {name} ")]
    assert len(figures) == 1, f"{name} --smoke printed {len(figures)} SMOKE FIGURES lines:\n{tail}"
    assert banner < figures[0], f"{name} printed figures before saying it is a smoke run"
    payload = json.loads(lines[figures[0]].removeprefix(f"SMOKE FIGURES {name} "))
    assert isinstance(payload, dict) and _finite(payload) > 0, f"{name}: no finite figure in {payload}"
