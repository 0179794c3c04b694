"""What a finished learner reports, and where it writes it."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any


@dataclass
class LearnerSummary:
    """What a finished learner reports (also written to run_dir/summary.json)."""

    run_id: str
    num_timesteps: int
    n_updates: int
    weights_version: int
    episodes: int
    checkpoint: str | None
    counters: dict[str, int]
    actors: dict[str, dict[str, int]]
    metrics: dict[str, float]
    wall_s: float
    exploration: dict[str, Any]
    smoothness: dict[str, Any]
    evaluations: list[dict[str, Any]]
    failure: str = ""
    """Why the learner ended abnormally (the main loop raised, or a step on the way out failed); "" if
    it did not. `steady-learner` exits 1 when it is set."""
    algorithm: str = "sac"
    final_evaluation: dict[str, Any] | None = None
    """The final evaluation's result (`final_eval.FinalEvaluation.result`); None when the run asks
    for none (final_eval_episodes 0)."""

    def write(self, run_dir: Path) -> None:
        """Write run_dir/summary.json."""
        (run_dir / "summary.json").write_text(json.dumps(asdict(self), indent=2))
