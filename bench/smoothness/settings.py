"""Hyperparameters and evaluation protocol of one grid run, scaled to the budget.

The paper's protocol ("Experiment setup"): 1 million steps, gradient updates only at the end of each
episode, 20 deterministic evaluation episodes of mu(s) every 10,000 steps, 10 seeds. Everything here
is a function of the budget that gives exactly that protocol at `--budget 1000000` (the entries'
own n_timesteps) and shrinks it for shorter budgets:

* ``learning_starts``: ``round(entry learning_starts x budget / entry n_timesteps)`` (at least 1)
  when the budget is below the entry's n_timesteps, else the entry's value (10000 for the PyBullet
  entries, so 1 % of the budget);
* evaluation interval: ``min(10000, budget // 10)``: the paper's 10,000 once the budget reaches
  100,000 steps, else 10 evaluation points over the run;
* evaluation episodes: 20 once the budget reaches 100,000 steps, else
  ``max(3, ceil(20 x budget / 100000))``.

`--eval-every`, `--eval-episodes` and `-p learning_starts=...` override these.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import yaml

HERE = Path(__file__).resolve().parent
HYPERPARAMS = HERE / "sac_pybullet.yml"

PAPER_BUDGET = 1_000_000
PAPER_EVAL_EVERY = 10_000
PAPER_EVAL_EPISODES = 20
FULL_EVAL_BUDGET = 100_000
"""From this budget on, evaluations follow the paper exactly (every 10,000 steps, 20 episodes)."""
MIN_EVAL_EPISODES = 3

EPISODIC_OVERRIDES: dict[str, Any] = {"train_freq": [1, "episode"], "gradient_steps": -1}
"""What --train-mode episodic changes in an entry (the paper's "train frequency: episodic")."""


def load_entry(path: Path, entry: str) -> dict[str, Any]:
    """One entry of a Zoo-style YAML file keyed by env id."""
    loaded = yaml.safe_load(path.read_text()) or {}
    if not isinstance(loaded, dict) or entry not in loaded:
        have = ", ".join(map(str, loaded)) if isinstance(loaded, dict) else "none"
        raise KeyError(f"{path} has no entry {entry!r} (it has {have})")
    return dict(loaded[entry])


def scaled_learning_starts(entry: dict[str, Any], budget: int) -> int:
    """The entry's learning_starts, scaled by budget / n_timesteps when the budget is smaller."""
    starts = int(entry.get("learning_starts", 100))
    full = int(float(entry.get("n_timesteps", budget)))
    if budget >= full:
        return starts
    return max(1, round(starts * budget / full))


def run_overrides(
    entry: dict[str, Any], budget: int, train_mode: str, user: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The `-p` overrides of one run: budget, scaled learning_starts, train-mode keys, then `user`
    (which win over all of them)."""
    overrides: dict[str, Any] = {"n_timesteps": budget}
    starts = scaled_learning_starts(entry, budget)
    if starts != entry.get("learning_starts"):
        overrides["learning_starts"] = starts
    if train_mode == "episodic":
        overrides.update(EPISODIC_OVERRIDES)
    overrides.update(user or {})
    return overrides


def default_eval_every(budget: int) -> int:
    return max(1, min(PAPER_EVAL_EVERY, budget // 10))


def default_eval_episodes(budget: int) -> int:
    if budget >= FULL_EVAL_BUDGET:
        return PAPER_EVAL_EPISODES
    return max(MIN_EVAL_EPISODES, math.ceil(PAPER_EVAL_EPISODES * budget / FULL_EVAL_BUDGET))


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def default_jobs(train_mode: str, cores: int | None = None) -> int:
    """Runs at once. A run is a learner, one training actor and one evaluation actor, torch on one
    thread each. In episodic mode the training actor waits at each reset while the learner trains
    (the two take turns on one core) and the evaluation actor needs a share of another: 2 cores per
    run. In ratio mode all three run at once: 3 cores per run."""
    per_run = 2 if train_mode == "episodic" else 3
    return max(1, (cores or available_cores()) // per_run)


def parse_params(items: list[str]) -> dict[str, Any]:
    """`KEY=VALUE` items (values read as YAML, as the learner does) into a mapping; later items win."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"-p {item!r}: expected KEY=VALUE")
        out[key.strip()] = yaml.safe_load(value)
    return out


def format_value(value: Any) -> str:
    """A value as `-p` text the learner reads back as YAML: plain strings as they are (the Zoo's
    `dict(net_arch=[64, 64])`), anything else as JSON (a subset of YAML)."""
    if isinstance(value, str) and yaml.safe_load(value) == value:
        return value
    return json.dumps(value)
