"""The run's episode records: every episode report to `episodes.csv`, evaluations grouped by the step
they belong to in `evaluations.csv`, and the smoothness summary (training and evaluation kept apart).
An episode cut short (`EpisodeReport.cut`) is written to `episodes.csv` only: the means and the
evaluations are over complete episodes.

An evaluation point is complete once `eval_episodes` deterministic episodes with the same
`eval_at_step` have arrived (from one or several evaluation actors); it is written then, once.
"""

from __future__ import annotations

import csv
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from steady_shared.episode_csv import EPISODE_COLUMNS, report_cells, upgrade_header
from steady_shared.protocol.messages import EpisodeReport

EVALUATION_COLUMNS = (
    "num_timesteps",
    "episodes",
    "mean_return",
    "std_return",
    "mean_continuity_cost",
    "mean_abs_action_diff",
)


class _Sums:
    """Running sums of one kind of episode (training or evaluation), overall and per actor."""

    def __init__(self) -> None:
        self.count = 0
        self.totals: dict[str, float] = defaultdict(float)

    def add(self, report: EpisodeReport) -> None:
        self.count += 1
        for name in (
            "episode_return",
            "reward_primary",
            "reward_penalty",
            "continuity_cost",
            "mean_abs_action_diff",
        ):
            self.totals[name] += float(getattr(report, name))

    def means(self) -> dict[str, Any]:
        out: dict[str, Any] = {"episodes": self.count}
        for name, total in self.totals.items():
            out[name] = total / self.count if self.count else 0.0
        return out


class EpisodeRecords:
    """Appends to the run folder's CSV files and keeps the per-run and per-actor smoothness means."""

    def __init__(self, run_dir: Path, eval_episodes: int) -> None:
        self.eval_episodes = eval_episodes
        self._episodes_path = run_dir / "episodes.csv"
        self._evaluations_path = run_dir / "evaluations.csv"
        self._pending: dict[int, list[EpisodeReport]] = defaultdict(list)
        self._expected: dict[int, int] = {}
        """Episodes an evaluation point needs when not `eval_episodes` (the final evaluation's)."""
        self.completed: dict[int, dict[str, Any]] = {}
        self._train, self._eval = _Sums(), _Sums()
        self._per_actor: dict[tuple[str, bool], _Sums] = defaultdict(_Sums)
        for path, columns in (
            (self._episodes_path, EPISODE_COLUMNS),
            (self._evaluations_path, EVALUATION_COLUMNS),
        ):
            if not path.exists():  # a resumed run appends to what it wrote before
                with path.open("w", newline="") as handle:
                    csv.writer(handle).writerow(columns)
        upgrade_header(self._episodes_path)  # a run resumed from an older version

    def add(self, report: EpisodeReport) -> dict[str, Any] | None:
        """Record one report; returns the evaluation it completed, if any."""
        with self._episodes_path.open("a", newline="") as handle:
            csv.writer(handle).writerow(report_cells(report))
        if report.cut:  # in the file, kept out of the means and the evaluations
            return None
        (self._eval if report.deterministic else self._train).add(report)
        self._per_actor[(report.actor_id, report.deterministic)].add(report)
        if not report.deterministic or report.eval_at_step <= 0 or report.eval_at_step in self.completed:
            return None
        group = self._pending[report.eval_at_step]
        group.append(report)
        if len(group) < self._expected.get(report.eval_at_step, self.eval_episodes):
            return None
        returns = np.array([r.episode_return for r in group], dtype=np.float64)
        row = {
            "num_timesteps": report.eval_at_step,
            "episodes": len(group),
            "mean_return": float(returns.mean()),
            "std_return": float(returns.std()),
            "mean_continuity_cost": float(np.mean([r.continuity_cost for r in group])),
            "mean_abs_action_diff": float(np.mean([r.mean_abs_action_diff for r in group])),
        }
        self.completed[report.eval_at_step] = row
        del self._pending[report.eval_at_step]
        with self._evaluations_path.open("a", newline="") as handle:
            csv.writer(handle).writerow([_cell(row[c]) for c in EVALUATION_COLUMNS])
        return row

    def expect(self, point: int, episodes: int) -> None:
        """Evaluation point `point` is complete with `episodes` episodes (the final evaluation)."""
        self._expected[point] = episodes

    def smoothness(self) -> dict[str, Any]:
        """Means of the smoothness metrics and reward terms: training, evaluation, and per actor."""
        per_actor: dict[str, dict[str, Any]] = defaultdict(dict)
        for (actor_id, deterministic), sums in sorted(self._per_actor.items()):
            per_actor[actor_id]["eval" if deterministic else "train"] = sums.means()
        return {"train": self._train.means(), "eval": self._eval.means(), "actors": dict(per_actor)}


def _cell(value: object) -> object:
    return int(value) if isinstance(value, bool) else value
