"""One finished `steady-local` run directory -> one row of runs.csv; reading and writing runs.csv.

A run directory holds what the launcher writes:

* ``summary.json``: ``num_timesteps``, ``n_updates``, ``counters`` (``transport/lost``) and
  ``smoothness``: ``{"train": {"continuity_cost", "mean_abs_action_diff", "episodes"}, "eval": {...}}``;
* ``evaluations.csv``: one row per evaluation point, columns ``num_timesteps, episodes, mean_return,
  std_return, mean_continuity_cost, mean_abs_action_diff``;
* ``episodes.csv``: one row per episode report, columns ``actor_id, deterministic, steps_total, length,
  episode_return, continuity_cost, mean_abs_action_diff, reward_primary, reward_penalty``.

The row's figures:

* ``final_eval_return`` / ``final_eval_std``: ``mean_return`` / ``std_return`` of the last evaluation
  (largest ``num_timesteps``), the paper's "Return";
* ``train_continuity_cost`` / ``train_mean_abs_action_diff``: mean over the run's training episodes
  (warm-up episodes included), the paper's C_train; from ``summary.json``'s ``smoothness.train``, or,
  where the summary has none, the mean over the non-deterministic rows of ``episodes.csv``;
* ``eval_continuity_cost`` / ``eval_mean_abs_action_diff``: those of the last evaluation (the final
  deterministic policy), from ``evaluations.csv``, else ``smoothness.eval`` of the summary.
"""

from __future__ import annotations

import csv
import json
import math
import statistics
from pathlib import Path
from typing import Any

RUN_COLUMNS = (
    "env",
    "strategy",
    "seed",
    "budget",
    "final_eval_return",
    "final_eval_std",
    "final_eval_episodes",
    "final_eval_timesteps",
    "n_evaluations",
    "train_continuity_cost",
    "train_mean_abs_action_diff",
    "train_episodes",
    "eval_continuity_cost",
    "eval_mean_abs_action_diff",
    "num_timesteps",
    "n_updates",
    "wall_s",
    "steps_per_s",
    "lost_transitions",
    "sync_timeouts",
    "run_dir",
)
"""runs.csv columns, in order."""

NUMERIC = {c for c in RUN_COLUMNS if c not in ("env", "strategy", "run_dir")}


class RunIncomplete(RuntimeError):
    """A run directory lacks a file (or a figure) the row needs."""


def _read_csv(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def _float(value: Any) -> float:
    if value is None or value == "":
        return math.nan
    return float(value)


def _truthy(value: str) -> bool:
    return value.strip().lower() in ("1", "true", "yes")


def final_evaluation(run_dir: Path) -> tuple[dict[str, str] | None, int]:
    """The last evaluation row (largest num_timesteps) of evaluations.csv and the number of rows."""
    rows = _read_csv(run_dir / "evaluations.csv")
    if not rows:
        return None, 0
    return max(rows, key=lambda r: float(r["num_timesteps"])), len(rows)


def training_smoothness(run_dir: Path, summary: dict[str, Any]) -> tuple[float, float, int]:
    """(continuity cost, mean abs action diff, episodes) over the training episodes."""
    train = (summary.get("smoothness") or {}).get("train") or {}
    if "continuity_cost" in train:
        return (
            _float(train["continuity_cost"]),
            _float(train.get("mean_abs_action_diff")),
            int(train.get("episodes", 0)),
        )
    rows = [r for r in _read_csv(run_dir / "episodes.csv") if not _truthy(r.get("deterministic", ""))]
    if not rows:
        return math.nan, math.nan, 0
    return (
        statistics.fmean(float(r["continuity_cost"]) for r in rows),
        statistics.fmean(float(r["mean_abs_action_diff"]) for r in rows),
        len(rows),
    )


def collect_run(
    run_dir: Path, *, env: str, strategy: str, seed: int, budget: int, wall_s: float
) -> dict[str, Any]:
    """The runs.csv row of one finished run; RunIncomplete if summary.json or every evaluation is missing."""
    summary_path = run_dir / "summary.json"
    if not summary_path.exists():
        raise RunIncomplete(f"{run_dir}: no summary.json")
    summary: dict[str, Any] = json.loads(summary_path.read_text())
    last, n_evals = final_evaluation(run_dir)
    if last is None:
        raise RunIncomplete(f"{run_dir}: no evaluation in evaluations.csv")
    train_cost, train_diff, train_episodes = training_smoothness(run_dir, summary)
    eval_summary = (summary.get("smoothness") or {}).get("eval") or {}
    eval_cost = _float(last.get("mean_continuity_cost", eval_summary.get("continuity_cost")))
    eval_diff = _float(last.get("mean_abs_action_diff", eval_summary.get("mean_abs_action_diff")))
    steps = int(summary.get("num_timesteps", 0))
    return {
        "env": env,
        "strategy": strategy,
        "seed": seed,
        "budget": budget,
        "final_eval_return": float(last["mean_return"]),
        "final_eval_std": _float(last.get("std_return")),
        "final_eval_episodes": int(float(last.get("episodes") or 0)),
        "final_eval_timesteps": int(float(last["num_timesteps"])),
        "n_evaluations": n_evals,
        "train_continuity_cost": train_cost,
        "train_mean_abs_action_diff": train_diff,
        "train_episodes": train_episodes,
        "eval_continuity_cost": eval_cost,
        "eval_mean_abs_action_diff": eval_diff,
        "num_timesteps": steps,
        "n_updates": int(summary.get("n_updates", 0)),
        "wall_s": round(wall_s, 2),
        "steps_per_s": round(steps / wall_s, 2) if wall_s > 0 else math.nan,
        "lost_transitions": int((summary.get("counters") or {}).get("transport/lost", 0)),
        "sync_timeouts": _sync_timeouts(run_dir),
        "run_dir": str(run_dir),
    }


def _sync_timeouts(run_dir: Path) -> int:
    """Resets at which a training actor stopped waiting for fresh weights (0 when the episodic protocol
    held throughout)."""
    total = 0
    for path in run_dir.glob("actor-*.json"):
        try:
            total += int(json.loads(path.read_text()).get("sync_timeouts", 0))
        except (OSError, ValueError):
            continue
    return total


def write_runs_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """Write rows (RUN_COLUMNS, in that order) to path, replacing it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(RUN_COLUMNS), extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow(row)
    tmp.replace(path)


def read_runs_csv(path: Path) -> list[dict[str, Any]]:
    """runs.csv rows, numeric columns as float (seed and budget as int); empty cells become NaN."""
    rows: list[dict[str, Any]] = []
    for raw in _read_csv(path):
        row: dict[str, Any] = dict(raw)
        for key in NUMERIC & raw.keys():
            row[key] = _float(raw[key])
        row["seed"] = int(row["seed"])
        row["budget"] = int(row["budget"])
        rows.append(row)
    return rows
