"""A run's evaluation points, computed by the database from its deterministic episode reports.

An evaluation point is a multiple of the run's `eval.every_steps`, or the final evaluation's point
(the final weights' step count); its episodes are the deterministic reports tagged with it
(`eval_at_step`), from one or several actors. As the learner does (`evaluations.csv`, `summary.json`'s
`evaluations`), a point counts its first `eval.episodes` reports by arrival (the final evaluation's
point, one that is no multiple of `every_steps`, its first `eval.final_episodes`; when the final step
is a multiple, the evaluation actors' point there is the final evaluation) and is complete once it has
that many; the api also lists points still in progress.
`std_return` is the population standard deviation (numpy's default, as the learner writes it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from sqlalchemy import case, func, literal, or_, select
from sqlalchemy.orm import Session

from steady_api import models

Episode = models.Episode


@dataclass(frozen=True)
class Protocol:
    """A run's evaluation protocol, as its spec's `eval` says."""

    every_steps: int
    episodes: int
    final_episodes: int

    def episodes_at(self, step: int) -> int:
        """The episodes evaluation point `step` counts: `final_episodes` for the final evaluation's
        point (no multiple of `every_steps`), `episodes` for the others."""
        final = not self.every_steps or step % self.every_steps != 0
        return self.final_episodes if final and self.final_episodes else self.episodes

    def sql_episodes_at(self, step: Any) -> Any:
        """`episodes_at` as an SQL expression of the column `step`."""
        if not self.final_episodes:
            return literal(self.episodes)
        if not self.every_steps:
            return literal(self.final_episodes)
        return case((step % self.every_steps != 0, self.final_episodes), else_=self.episodes)


def evaluation_points(
    db: Session, run_id: str, protocol: Protocol, *, limit: int, offset: int
) -> tuple[list[dict[str, Any]], int]:
    """(points in step order, from `offset`, at most `limit`; how many points the run has)."""
    numbered = (
        select(
            Episode.eval_at_step.label("step"),
            Episode.episode_return.label("ret"),
            Episode.continuity_cost.label("cost"),
            Episode.mean_abs_action_diff.label("diff"),
            func.row_number().over(partition_by=Episode.eval_at_step, order_by=Episode.id).label("n"),
        )
        .where(
            Episode.run_id == run_id,
            Episode.deterministic.is_(True),
            Episode.eval_at_step > 0,
            or_(Episode.cut.is_(None), Episode.cut.is_(False)),
        )
        .subquery()
    )
    firsts = select(numbered).where(numbered.c.n <= protocol.sql_episodes_at(numbered.c.step)).subquery()
    total = db.scalar(select(func.count(func.distinct(firsts.c.step)))) or 0
    rows = db.execute(
        select(
            firsts.c.step,
            func.count(),
            func.avg(firsts.c.ret),
            func.avg(firsts.c.ret * firsts.c.ret),
            func.avg(firsts.c.cost),
            func.avg(firsts.c.diff),
        )
        .group_by(firsts.c.step)
        .order_by(firsts.c.step)
        .limit(limit)
        .offset(offset)
    )
    points = []
    for step, count, mean, mean_square, cost, diff in rows:
        points.append(
            {
                "num_timesteps": int(step),
                "episodes": int(count),
                "complete": int(count) >= protocol.episodes_at(int(step)),
                "mean_return": float(mean),
                "std_return": math.sqrt(max(0.0, float(mean_square) - float(mean) ** 2)),
                "mean_continuity_cost": float(cost),
                "mean_abs_action_diff": None if diff is None else float(diff),
            }
        )
    return points, int(total)
