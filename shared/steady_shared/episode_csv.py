"""The run folder's `episodes.csv`: one row per EpisodeReport the learner accepted, in arrival order.

Written by the learner (`steady_learner.records`), read back by the api to catch up on the reports
it missed while it was down (`steady_api.catchup`), and by people. Every field of the report but
`run_id` (the folder's run) is a column, so a row is the whole report: `report_from_row` rebuilds it.
Rows of files written before `seq`, `policy_version`, `dropped_batches` and `lead_wait_s` were
columns have those cells empty and cannot be rebuilt; an empty `intervened_steps` (a file from
before interventions) reads 0.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from steady_shared.protocol.codec import ProtocolError, decode, encode
from steady_shared.protocol.messages import EpisodeReport

EPISODE_COLUMNS = (
    "actor_id",
    "deterministic",
    "episode",
    "steps_total",
    "weights_timesteps",
    "eval_at_step",
    "length",
    "episode_return",
    "reward_primary",
    "reward_penalty",
    "continuity_cost",
    "mean_abs_action_diff",
    "noise_seed",
    "noise_resamples",
    "achieved_hz",
    "jitter_p99_ms",
    "cut",
    "lead_steps",
    "seq",
    "policy_version",
    "dropped_batches",
    "lead_wait_s",
    "intervened_steps",
)
_EMPTY_MEANS: dict[str, str] = {"intervened_steps": "0"}
"""Columns whose empty cell (a row written before the column existed) has a known value."""
_BOOLS = ("deterministic", "cut")
_FLOATS = (
    "episode_return",
    "reward_primary",
    "reward_penalty",
    "continuity_cost",
    "mean_abs_action_diff",
    "achieved_hz",
    "jitter_p99_ms",
    "lead_wait_s",
)


def report_cells(report: EpisodeReport) -> list[object]:
    """The row of `report` (booleans as 0 / 1)."""
    return [int(v) if isinstance(v := getattr(report, c), bool) else v for c in EPISODE_COLUMNS]


def report_from_row(row: dict[str, str], run_id: str) -> EpisodeReport:
    """The report a row holds; ValueError naming the column when a cell is empty or not of its type
    (the message's own checks, ranges and finite floats, raise ValueError too)."""
    values: dict[str, Any] = {"run_id": run_id}
    for column in EPISODE_COLUMNS:
        cell = row.get(column) or _EMPTY_MEANS.get(column)
        if cell is None or cell == "":
            raise ValueError(f"column {column} is empty")
        try:
            if column in _BOOLS:
                values[column] = {"0": False, "1": True, "False": False, "True": True}[cell]
            elif column in _FLOATS:
                values[column] = float(cell)
            elif column == "actor_id":
                values[column] = cell
            else:
                values[column] = int(cell)
        except (KeyError, ValueError):
            raise ValueError(f"column {column} holds {cell[:40]!r}") from None
    try:
        report = EpisodeReport(**values)
        return decode(encode(report), expect=EpisodeReport)  # the wire's own field checks
    except (ProtocolError, TypeError) as error:
        raise ValueError(f"not a valid episode report: {error}") from None


def read_reports(path: Path, run_id: str) -> Iterator[tuple[int, EpisodeReport | str]]:
    """(line number, report) for each row of an episodes.csv, or (line, reason) for a row that cannot
    be rebuilt; nothing when the file does not exist."""
    try:
        handle = path.open(newline="")
    except FileNotFoundError:
        return
    with handle:
        for line, row in enumerate(csv.DictReader(handle), start=2):
            try:
                yield line, report_from_row(row, run_id)
            except (ValueError, TypeError) as error:
                yield line, str(error)


def upgrade_header(path: Path) -> None:
    """Give an episodes.csv written with fewer columns (an older learner, a resumed run) today's
    header, the old rows' new cells empty, so that the rows appended next line up with it."""
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    if not rows or tuple(rows[0]) == EPISODE_COLUMNS:
        return
    old = rows[0]
    if set(old) - set(EPISODE_COLUMNS):
        raise ValueError(
            f"{path} has columns this version does not know: {sorted(set(old) - set(EPISODE_COLUMNS))}"
        )
    part = path.with_name(path.name + ".part")
    with part.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(EPISODE_COLUMNS)
        for cells in rows[1:]:
            by_name = dict(zip(old, cells, strict=False))
            writer.writerow([by_name.get(column, "") for column in EPISODE_COLUMNS])
    part.replace(path)
