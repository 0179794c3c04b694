"""Smoke mode, which every benchmark script has (`--smoke`): the real code path on a tiny budget, said to be
a smoke run before anything else is printed, its figures one `SMOKE FIGURES <name> {json}` line, its
files in a temporary folder. tests/bench/test_bench_smoke.py runs each script's smoke mode. Scripts
import this module as `smoke` (`smoke.add_flag(parser)`, `smoke.banner(name)`, ...)."""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

SMOKE_HELP = (
    "smoke mode: run the real code path on a tiny budget (seconds) and print its figures labelled "
    "SMOKE; they check that the benchmark still works and are not measurements (overrides the budget "
    "flags; files go to a temporary folder unless --out is given)"
)


def add_flag(parser: argparse.ArgumentParser) -> None:
    """The `--smoke` flag every benchmark script takes (tests/bench/test_bench_smoke.py runs it)."""
    parser.add_argument("--smoke", action="store_true", help=SMOKE_HELP)


def banner(name: str) -> None:
    """Say, before anything else is printed, that what follows is a smoke run."""
    print(
        f"SMOKE RUN of {name}: tiny budget; every figure below checks the code path and is not a measurement",
        flush=True,
    )


def out(name: str) -> Path:
    """A fresh temporary folder for a smoke run's files: a smoke run is not a result for bench/results/."""
    return Path(tempfile.mkdtemp(prefix=f"steady-smoke-{name}-"))


def _finite_numbers(value: Any) -> int:
    if isinstance(value, bool):
        return 0
    if isinstance(value, int | float):
        return int(math.isfinite(value))
    if isinstance(value, Mapping):
        return sum(_finite_numbers(v) for v in value.values())
    if isinstance(value, list | tuple):
        return sum(_finite_numbers(v) for v in value)
    return 0


def figures(name: str, figures: Mapping[str, Any]) -> None:
    """Print a smoke run's figures as one labelled JSON line, `SMOKE FIGURES <name> {...}`.

    Raises if there is no finite number among them: a smoke run that measured nothing has failed.
    """
    if not _finite_numbers(figures):
        raise RuntimeError(f"smoke run of {name} produced no finite figure: {figures}")
    print(f"SMOKE FIGURES {name} {json.dumps(dict(figures), default=str)}", flush=True)


def require(ok: bool, what: str) -> None:
    """Fail a smoke run whose tiny result is not what the code path must give (`what` says what)."""
    if not ok:
        raise SystemExit(f"SMOKE FAILED: {what}")
