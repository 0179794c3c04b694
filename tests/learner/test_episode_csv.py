"""The run folder's episodes.csv holds whole reports: what the learner writes the api rebuilds exactly
(its catch-up after a restart), an older file gets today's header, and bad rows are named."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from steady_learner.records import EpisodeRecords
from steady_shared.episode_csv import EPISODE_COLUMNS, read_reports, report_from_row, upgrade_header
from steady_shared.protocol.messages import EpisodeReport

REPORT = EpisodeReport(
    run_id="run",
    actor_id="worker-0",
    seq=41,
    policy_version=7,
    episode=12,
    steps_total=2600,
    length=200,
    episode_return=-1234.5678901234567,
    continuity_cost=0.123456789,
    deterministic=False,
    achieved_hz=99.87,
    jitter_p99_ms=1.25,
    dropped_batches=2,
    mean_abs_action_diff=0.3,
    reward_primary=-1000.25,
    reward_penalty=-234.3,
    noise_seed=2**32 - 1,
    noise_resamples=25,
    weights_timesteps=2400,
    eval_at_step=0,
    lead_wait_s=0.5,
    lead_steps=12,
    cut=True,
)


def test_what_the_learner_writes_is_read_back_as_the_same_reports(tmp_path: Path) -> None:
    records = EpisodeRecords(tmp_path, eval_episodes=1)
    evaluation = EpisodeReport(
        **{
            **{f: getattr(REPORT, f) for f in REPORT.__dataclass_fields__},
            "deterministic": True,
            "cut": False,
            "seq": 42,
        }
    )
    records.add(REPORT)
    records.add(evaluation)
    assert [report for _, report in read_reports(tmp_path / "episodes.csv", "run")] == [REPORT, evaluation]
    assert list(read_reports(tmp_path / "missing.csv", "run")) == []


def test_an_older_file_gets_todays_header_and_its_rows_are_named_not_rebuilt(tmp_path: Path) -> None:
    path = tmp_path / "episodes.csv"
    old = [c for c in EPISODE_COLUMNS if c not in ("seq", "policy_version", "dropped_batches", "lead_wait_s")]
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(old)
        writer.writerow(
            [
                getattr(REPORT, c) if not isinstance(getattr(REPORT, c), bool) else int(getattr(REPORT, c))
                for c in old
            ]
        )
    EpisodeRecords(tmp_path, eval_episodes=1).add(REPORT)  # a run resumed by this version
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    assert tuple(rows[0]) == EPISODE_COLUMNS and all(len(r) == len(EPISODE_COLUMNS) for r in rows)
    (line, reason), (_, report) = read_reports(path, "run")
    assert line == 2 and reason == "column seq is empty"
    assert report == REPORT
    upgrade_header(path)  # idempotent
    assert path.read_text().count("\n") == 3
    (tmp_path / "odd.csv").write_text("actor_id,colour\nw,blue\n")
    with pytest.raises(ValueError, match=r"columns this version does not know: \['colour'\]"):
        upgrade_header(tmp_path / "odd.csv")


@pytest.mark.parametrize(
    ("column", "cell", "reason"),
    [
        ("deterministic", "maybe", "column deterministic holds 'maybe'"),
        ("seq", "1.5", "column seq holds '1.5'"),
        ("episode_return", "nan", "finite"),
        ("seq", str(2**64), "not a valid episode report"),
        ("length", "0", "not a valid episode report"),
    ],
)
def test_a_damaged_row_is_refused_with_its_reason(column: str, cell: str, reason: str) -> None:
    row = {c: str(int(v) if isinstance(v := getattr(REPORT, c), bool) else v) for c in EPISODE_COLUMNS}
    row[column] = cell
    with pytest.raises(ValueError, match=reason):
        report_from_row(row, "run")
