"""Time series of a run, read from the database and downsampled there.

Two sources, one naming scheme (`area/name`):

- episode reports (`episodes` table): `episode/return`, `episode/continuity_cost`, `episode/length`,
  `episode/mean_abs_action_diff`, `episode/reward_primary`, `episode/reward_penalty`,
  `episode/intervention_rate` (intervened steps over the episode's length),
  `actor/achieved_hz`, `actor/jitter_p99_ms` for training episodes at their `run_step`, and `eval/return`,
  `eval/continuity_cost`, `eval/mean_abs_action_diff` for deterministic episodes at their evaluation
  point (`eval_at_step`, else `run_step`);
- metric points (`metric_points` table): every metric and counter of the learner's status (losses,
  `train/ent_coef`, `rollout/*`, `transport/*`...), `learner/steps_per_s`, `learner/updates_per_s` and
  `policy/std`, at the learner's `num_timesteps`.

Downsampling (bucket means): when a series has more than `max_points` points after `since_step`, the
step range `[lo, hi]` is cut into `max_points` equal-width buckets and each non-empty bucket becomes
one point `(mean step, mean value)`, computed by the database (`GROUP BY`), so a long run costs one
indexed scan and returns at most `max_points` rows. Means keep the trend of a noisy return curve;
spikes are flattened (LTTB would keep them, at the price of reading every point into Python).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy import ColumnElement, Select, and_, distinct, func, or_, select
from sqlalchemy.orm import Session

from steady_api import models

Episode = models.Episode
_EVAL_STEP = func.coalesce(func.nullif(Episode.eval_at_step, 0), Episode.run_step)
COMPLETE = or_(Episode.cut.is_(None), Episode.cut.is_(False))
"""Episodes the env ended (a report of protocol version 4 or older has no `cut`: counted complete)."""

EPISODE_SERIES: dict[str, tuple[Any, bool]] = {
    "episode/return": (Episode.episode_return, False),
    "episode/continuity_cost": (Episode.continuity_cost, False),
    "episode/length": (Episode.length, False),
    "episode/mean_abs_action_diff": (Episode.mean_abs_action_diff, False),
    "episode/reward_primary": (Episode.reward_primary, False),
    "episode/reward_penalty": (Episode.reward_penalty, False),
    "episode/intervention_rate": (func.coalesce(Episode.intervened_steps, 0) * 1.0 / Episode.length, False),
    "actor/achieved_hz": (Episode.achieved_hz, False),
    "actor/jitter_p99_ms": (Episode.jitter_p99_ms, False),
    "eval/return": (Episode.episode_return, True),
    "eval/continuity_cost": (Episode.continuity_cost, True),
    "eval/mean_abs_action_diff": (Episode.mean_abs_action_diff, True),
}
"""Series computed from episode reports: name -> (column, deterministic episodes?)."""

DOWNSAMPLING = "bucket-mean"


def _source(db: Session, run_id: str, name: str) -> tuple[Any, Any, ColumnElement[bool]] | None:
    """(step expression, value expression, filter) of a series."""
    if name in EPISODE_SERIES:
        column, deterministic = EPISODE_SERIES[name]
        step = _EVAL_STEP if deterministic else Episode.run_step
        where = and_(
            Episode.run_id == run_id,
            Episode.deterministic.is_(deterministic),
            column.is_not(None),
            COMPLETE,
        )
        return step, column, where
    point = models.MetricPoint
    return point.step, point.value, and_(point.run_id == run_id, point.name == name)


def read_series(
    db: Session, run_id: str, name: str, *, since_step: int, max_points: int
) -> list[tuple[float, float]]:
    source = _source(db, run_id, name)
    if source is None:
        return []
    step, value, where = source
    where = and_(where, step >= since_step)
    lo, hi, count = db.execute(select(func.min(step), func.max(step), func.count()).where(where)).one()
    if not count:
        return []
    base: Select[Any]
    if count <= max_points or hi == lo:
        if count > max_points:  # all at one step: one mean
            base = select(func.avg(step), func.avg(value)).where(where)
        else:
            base = select(step, value).where(where).order_by(step)
        return [(float(row[0]), float(row[1])) for row in db.execute(base)]
    span = int(hi) - int(lo) + 1
    bucket = ((step - int(lo)) * max_points) // span
    rows = db.execute(select(func.avg(step), func.avg(value)).where(where).group_by(bucket).order_by(bucket))
    return [(float(row[0]), float(row[1])) for row in rows]


def available(db: Session, run_id: str) -> list[str]:
    names = set(
        db.scalars(select(distinct(models.MetricPoint.name)).where(models.MetricPoint.run_id == run_id))
    )
    optional = {
        "mean_abs_action_diff": Episode.mean_abs_action_diff,
        "reward_primary": Episode.reward_primary,
    }
    for deterministic in (False, True):
        total, *present = db.execute(
            select(func.count(Episode.id), *(func.count(c) for c in optional.values())).where(
                Episode.run_id == run_id, Episode.deterministic.is_(deterministic)
            )
        ).one()
        if not total:
            continue
        missing = {key for key, count in zip(optional, present, strict=True) if not count}
        if "reward_primary" in missing:
            missing.add("reward_penalty")
        for name, (_, det) in EPISODE_SERIES.items():
            if det == deterministic and name.split("/", 1)[1] not in missing:
                names.add(name)
    return sorted(names)


def parse_names(text: str | None, known: Sequence[str]) -> list[str]:
    """The comma-separated `names` query value (empty: every available series)."""
    if not text:
        return list(known)
    names = [part.strip() for part in text.split(",") if part.strip()]
    seen: dict[str, None] = {}
    for name in names:
        seen.setdefault(name, None)
    return list(seen)
