"""The smoothness benchmark's bookkeeping: strategy names, budget scaling, run collection, report.

Hand-made run directories and runs.csv files with figures whose means and standard errors are
worked out by hand below; no Steady process is started.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench.smoothness import collect, report, settings, strategies  # noqa: E402

HC, HOP = "HalfCheetahBulletEnv-v0", "HopperBulletEnv-v0"

# (env, strategy, seed, final eval return, C_train)
FIXTURE = [
    # HalfCheetah none: return 2550 +/- 50/sqrt(3) = 28.87; C 2.60 +/- 0.1/sqrt(3) = 0.058
    (HC, "none", 0, 2500.0, 2.5),
    (HC, "none", 1, 2550.0, 2.6),
    (HC, "none", 2, 2600.0, 2.7),
    # gaussian: 3000 +/- 57.74; C 4.90 +/- 0.058
    (HC, "gaussian", 0, 2900.0, 4.8),
    (HC, "gaussian", 1, 3000.0, 4.9),
    (HC, "gaussian", 2, 3100.0, 5.0),
    # gsde-8: 2950 +/- 86.60 (std 150); C 4.10 +/- 0.058
    (HC, "gsde-8", 2, 3100.0, 4.2),  # out of order on purpose
    (HC, "gsde-8", 0, 2800.0, 4.0),
    (HC, "gsde-8", 1, 2950.0, 4.1),
    # Hopper: none on 2 seeds, 1650 +/- 50 (std 70.71); C 1.90 +/- 0.10; gaussian on 1 seed; no gsde-8
    (HOP, "none", 0, 1600.0, 1.8),
    (HOP, "none", 1, 1700.0, 2.0),
    (HOP, "gaussian", 0, 2400.0, 3.6),
]


def _row(env: str, strategy: str, seed: int, ret: float, cost: float, budget: int = 50_000) -> dict[str, Any]:
    return {
        "env": env,
        "strategy": strategy,
        "seed": seed,
        "budget": budget,
        "final_eval_return": ret,
        "final_eval_std": 10.0,
        "final_eval_episodes": 10,
        "final_eval_timesteps": budget,
        "n_evaluations": 10,
        "train_continuity_cost": cost,
        "train_mean_abs_action_diff": cost / 10,
        "train_episodes": 50,
        "eval_continuity_cost": cost / 2,
        "eval_mean_abs_action_diff": cost / 20,
        "num_timesteps": budget,
        "n_updates": budget,
        "wall_s": 100.0,
        "steps_per_s": budget / 100.0,
        "lost_transitions": 0,
        "run_dir": f"runs/{env}__{strategy}__s{seed}",
    }


@pytest.fixture
def runs_csv(tmp_path: Path) -> Path:
    path = tmp_path / "runs.csv"
    collect.write_runs_csv(path, [_row(*item) for item in FIXTURE])
    return path


# -- strategies -----------------------------------------------------------------------------------
def test_strategy_names_map_to_launcher_flags() -> None:
    flags = {
        s.name: s.launcher_flags()
        for s in strategies.parse_strategies(
            "none,gaussian,ou,param_noise,gsde-8,gsde-64,gsde-episodic,sde_obs-4,lowpass,lowpass-2,ou-0.3,gsde-8"
        )
    }
    assert list(flags)[-1] == "ou-0.3"  # the duplicate gsde-8 is dropped, order kept
    assert flags["none"] == ["--exploration", "none"]
    assert flags["gaussian"] == ["--exploration", "gaussian"]
    assert flags["ou"] == ["--exploration", "ou", "-e", "sigma=0.2"]
    assert flags["param_noise"] == ["--exploration", "param_noise", "-e", "sigma=0.2"]
    assert flags["ou-0.3"] == ["--exploration", "ou", "-e", "sigma=0.3"]
    assert flags["gsde-8"] == ["--exploration", "gsde", "-e", "sample_freq=8"]
    assert flags["gsde-episodic"] == ["--exploration", "gsde", "-e", "sample_freq=-1"]
    assert flags["sde_obs-4"] == ["--exploration", "sde_obs", "-e", "sample_freq=4"]
    assert flags["lowpass"] == ["--exploration", "lowpass"]
    assert flags["lowpass-2"] == ["--exploration", "lowpass", "-e", "cutoff_hz=2"]
    for bad in ("gsde-0", "gsde-x", "none-3", "ou-fast", "epsilon", ""):
        with pytest.raises(strategies.StrategyError):
            strategies.parse_strategies(bad)


def test_strategy_order_and_labels_follow_the_paper() -> None:
    names = ["gsde-episodic", "gsde-64", "param_noise", "gsde-8", "ou", "gaussian", "none", "mystery"]
    assert sorted(names, key=strategies.sort_key) == [
        "none",
        "gaussian",
        "ou",
        "param_noise",
        "gsde-8",
        "gsde-64",
        "gsde-episodic",
        "mystery",
    ]
    assert [
        strategies.label(n) for n in ("none", "gaussian", "ou", "param_noise", "gsde-8", "gsde-episodic")
    ] == ["w/o noise", "w/ unstructured", "w/ OU noise", "w/ param noise", "w/ gSDE-8", "w/ gSDE-episodic"]
    assert strategies.label("mystery") == "mystery"


# -- budget scaling -------------------------------------------------------------------------------
def test_paper_budget_is_the_paper_setting() -> None:
    entry = settings.load_entry(settings.HYPERPARAMS, HC)
    assert entry["learning_starts"] == 10000 and int(float(entry["n_timesteps"])) == 1_000_000
    overrides = settings.run_overrides(entry, 1_000_000, "episodic")
    assert overrides == {"n_timesteps": 1_000_000, "train_freq": [1, "episode"], "gradient_steps": -1}
    assert settings.default_eval_every(1_000_000) == 10_000
    assert settings.default_eval_episodes(1_000_000) == 20
    hopper = settings.load_entry(settings.HYPERPARAMS, HOP)
    assert hopper["learning_rate"] == "lin_7.3e-4" and hopper["buffer_size"] == 300000


def test_small_budgets_scale_warmup_and_evaluation() -> None:
    entry = settings.load_entry(settings.HYPERPARAMS, HC)
    assert settings.run_overrides(entry, 50_000, "ratio")["learning_starts"] == 500
    assert settings.run_overrides(entry, 2_000, "ratio") == {"n_timesteps": 2_000, "learning_starts": 20}
    user = settings.parse_params(["learning_starts=7", "policy_kwargs=dict(net_arch=[64, 64])"])
    assert settings.run_overrides(entry, 2_000, "ratio", user)["learning_starts"] == 7
    assert settings.format_value(user["policy_kwargs"]) == "dict(net_arch=[64, 64])"
    assert settings.format_value([1, "episode"]) == '[1, "episode"]'
    assert (settings.default_eval_every(1500), settings.default_eval_episodes(1500)) == (150, 3)
    assert (settings.default_eval_every(50_000), settings.default_eval_episodes(50_000)) == (5000, 10)
    assert (settings.default_eval_every(100_000), settings.default_eval_episodes(100_000)) == (10_000, 20)
    assert settings.default_jobs("episodic", cores=2) == 1
    assert settings.default_jobs("episodic", cores=16) == 8
    assert settings.default_jobs("ratio", cores=16) == 5


# -- collecting one run ---------------------------------------------------------------------------
def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def _run_dir(tmp_path: Path, with_smoothness: bool) -> Path:
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    summary: dict[str, Any] = {
        "num_timesteps": 3000,
        "n_updates": 2990,
        "counters": {"transport/lost": 4, "transport/duplicates": 0},
        "metrics": {},
    }
    if with_smoothness:
        summary["smoothness"] = {
            "train": {"continuity_cost": 3.25, "mean_abs_action_diff": 0.125, "episodes": 15},
            "eval": {"continuity_cost": 1.0, "mean_abs_action_diff": 0.05, "episodes": 9},
        }
    (run_dir / "summary.json").write_text(json.dumps(summary))
    evals = [  # the last evaluation is the one at 3000 steps, not the last line
        {
            "num_timesteps": 1000,
            "episodes": 3,
            "mean_return": -900.0,
            "std_return": 50.0,
            "mean_continuity_cost": 2.0,
            "mean_abs_action_diff": 0.1,
        },
        {
            "num_timesteps": 3000,
            "episodes": 3,
            "mean_return": -150.5,
            "std_return": 20.0,
            "mean_continuity_cost": 0.75,
            "mean_abs_action_diff": 0.03,
        },
        {
            "num_timesteps": 2000,
            "episodes": 3,
            "mean_return": -400.0,
            "std_return": 30.0,
            "mean_continuity_cost": 1.5,
            "mean_abs_action_diff": 0.07,
        },
    ]
    _write_csv(run_dir / "evaluations.csv", evals)
    episode = {
        "actor_id": "actor-0",
        "deterministic": "False",
        "steps_total": 200,
        "length": 200,
        "episode_return": -1000.0,
        "continuity_cost": 4.0,
        "mean_abs_action_diff": 0.2,
        "reward_primary": -1000.0,
        "reward_penalty": 0.0,
    }
    _write_csv(
        run_dir / "episodes.csv",
        [
            episode,
            {**episode, "continuity_cost": 2.0, "mean_abs_action_diff": 0.1},
            {**episode, "actor_id": "eval", "deterministic": "True", "continuity_cost": 99.0},
        ],
    )
    return run_dir


def test_collect_takes_the_last_evaluation_and_the_summary_smoothness(tmp_path: Path) -> None:
    row = collect.collect_run(
        _run_dir(tmp_path, True), env="Pendulum-v1", strategy="gsde-8", seed=0, budget=3000, wall_s=60.0
    )
    assert row["final_eval_return"] == -150.5 and row["final_eval_std"] == 20.0
    assert (
        row["final_eval_timesteps"] == 3000 and row["n_evaluations"] == 3 and row["final_eval_episodes"] == 3
    )
    assert (row["train_continuity_cost"], row["train_mean_abs_action_diff"], row["train_episodes"]) == (
        3.25,
        0.125,
        15,
    )
    assert (row["eval_continuity_cost"], row["eval_mean_abs_action_diff"]) == (0.75, 0.03)
    assert (row["lost_transitions"], row["n_updates"], row["steps_per_s"]) == (4, 2990, 50.0)


def test_collect_falls_back_to_training_rows_of_episodes_csv(tmp_path: Path) -> None:
    row = collect.collect_run(
        _run_dir(tmp_path, False), env="Pendulum-v1", strategy="ou", seed=1, budget=3000, wall_s=60.0
    )
    # the deterministic (evaluation) row with cost 99 is left out: (4 + 2) / 2
    assert row["train_continuity_cost"] == 3.0 and row["train_episodes"] == 2
    assert row["train_mean_abs_action_diff"] == pytest.approx(0.15)


def test_collect_refuses_a_run_without_evaluations(tmp_path: Path) -> None:
    run_dir = _run_dir(tmp_path, True)
    (run_dir / "evaluations.csv").unlink()
    with pytest.raises(collect.RunIncomplete):
        collect.collect_run(run_dir, env="x", strategy="none", seed=0, budget=1, wall_s=1.0)


def test_runs_csv_round_trip(runs_csv: Path) -> None:
    rows = collect.read_runs_csv(runs_csv)
    assert len(rows) == len(FIXTURE)
    assert runs_csv.read_text().splitlines()[0] == ",".join(collect.RUN_COLUMNS)
    assert rows[0]["seed"] == 0 and rows[0]["budget"] == 50_000 and rows[0]["final_eval_return"] == 2500.0


# -- statistics and table -------------------------------------------------------------------------
def test_means_and_standard_errors(runs_csv: Path) -> None:
    cells = report.aggregate(collect.read_runs_csv(runs_csv))
    gsde = cells[(50_000, HC, "gsde-8")]
    assert gsde.seeds == (0, 1, 2) and gsde.ret.n == 3
    assert gsde.ret.mean == pytest.approx(2950.0)
    assert gsde.ret.std == pytest.approx(150.0)
    assert gsde.ret.se == pytest.approx(150.0 / math.sqrt(3))
    assert gsde.c_train.mean == pytest.approx(4.1) and gsde.c_train.se == pytest.approx(0.1 / math.sqrt(3))
    hop_none = cells[(50_000, HOP, "none")]
    assert hop_none.ret.se == pytest.approx(50.0) and hop_none.c_train.se == pytest.approx(0.1)
    single = cells[(50_000, HOP, "gaussian")]
    assert single.ret.n == 1 and single.ret.mean == 2400.0 and math.isnan(single.ret.se)


def test_table_has_the_paper_layout(runs_csv: Path) -> None:
    table = report.render_table(collect.read_runs_csv(runs_csv))
    lines = table.splitlines()
    assert lines[0] == "# Smoothness benchmark: SAC return and continuity cost per exploration strategy"
    assert "## Budget 50,000 steps" in lines
    header = lines.index(
        f"| SAC | {HC} Return ↑ | C<sub>train</sub> ↓ | n | {HOP} Return ↑ | C<sub>train</sub> ↓ | n |"
    )
    assert lines[header + 1] == "|---|---|---|---|---|---|---|"
    # rows in the paper's order; bold: HalfCheetah return, gaussian best and gsde-8 not significantly
    # below it (Welch p ~ 0.66) while none is (p ~ 0.007); C_train, none alone; Hopper: no bold (n < 2)
    assert lines[header + 2 : header + 5] == [
        "| w/o noise | 2550 +/- 29 | **2.60** +/- 0.06 | 3 | 1650 +/- 50 | 1.90 +/- 0.10 | 2 |",
        "| w/ unstructured | **3000** +/- 58 | 4.90 +/- 0.06 | 3 | 2400 +/- n/a | 3.60 +/- n/a | 1 |",
        "| w/ gSDE-8 | **2950** +/- 87 | 4.10 +/- 0.06 | 3 | - | - | 0 |",
    ]
    assert lines[header + 5] == ""
    footer = lines[header + 6]
    assert (
        "standard error (sample std / sqrt(n))" in footer
        and "10 episodes of the last of a run's 10" in footer
    )
    assert "| all envs | w/o noise | 0.769 +/- 0.011 | 2.25 +/- 0.06 |" in lines
    assert f"{HC}: return / 3000.0 (best strategy mean)" in table


def test_no_bold_without_a_significant_difference() -> None:
    close = {"a": report.Stat.of([10.0, 11.0, 12.0]), "b": report.Stat.of([10.5, 11.5, 12.5])}
    assert report.highlighted(close, higher_is_better=True) == set()
    far = {**close, "c": report.Stat.of([1.0, 1.1, 1.2])}
    assert report.highlighted(far, higher_is_better=True) == {"a", "b"}
    assert report.highlighted(far, higher_is_better=False) == {"c"}


def test_normalization(runs_csv: Path) -> None:
    cells = report.aggregate(collect.read_runs_csv(runs_csv))
    panels, notes = report.pareto_points(cells, 50_000, [HC, HOP], "best")
    assert list(panels) == [HC, HOP, "all envs"]
    hc = {p.strategy: p for p in panels[HC]}
    assert hc["gaussian"].norm == 1.0
    assert hc["none"].norm == pytest.approx(0.85) and hc["none"].norm_se == pytest.approx(
        50 / math.sqrt(3) / 3000
    )
    assert hc["gsde-8"].c_train == pytest.approx(4.1)
    both = {p.strategy: p for p in panels["all envs"]}
    assert set(both) == {"none", "gaussian"}  # gsde-8 has no Hopper run
    assert both["none"].norm == pytest.approx((0.85 + 1650 / 2400) / 2)
    assert both["none"].norm_se == pytest.approx(math.hypot(50 / math.sqrt(3) / 3000, 50 / 2400) / 2)
    assert both["none"].c_train == pytest.approx(2.25)
    # negative returns (Pendulum): min-max over the strategy means, whatever --normalize says
    neg = report.aggregate(
        [
            _row("Pendulum-v1", s, k, r, 1.0)
            for s, k, r in [
                ("ou", 0, -400.0),
                ("ou", 1, -600.0),
                ("gsde-8", 0, -200.0),
                ("gsde-8", 1, -200.0),
            ]
        ]
    )
    panels, notes = report.pareto_points(neg, 50_000, ["Pendulum-v1"], "best")
    pts = {p.strategy: p for p in panels["Pendulum-v1"]}
    assert (pts["ou"].norm, pts["gsde-8"].norm) == (0.0, 1.0)
    assert pts["ou"].norm_se == pytest.approx(100.0 / 300.0)
    assert notes["Pendulum-v1"].startswith("min-max")


@pytest.mark.process
def test_report_command_writes_table_and_png(runs_csv: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "bench.smoothness.report", str(runs_csv.parent)],
        cwd=str(REPO),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    png = runs_csv.parent / "pareto.png"
    assert png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = (runs_csv.parent / "table.md").read_text()
    assert "| w/ gSDE-8 | **2950** +/- 87 | 4.10 +/- 0.06 | 3 | - | - | 0 |" in table
    assert "wrote" in proc.stdout


@pytest.mark.process
def test_report_separates_budgets(tmp_path: Path) -> None:
    rows = [_row(HC, "none", 0, 100.0, 1.0, budget=2000), _row(HC, "none", 0, 900.0, 2.0, budget=20_000)]
    collect.write_runs_csv(tmp_path / "runs.csv", rows)
    table, png = report.write_report(tmp_path)
    text = table.read_text()
    assert text.index("## Budget 2,000 steps") < text.index("## Budget 20,000 steps")
    assert "pareto.png, budget 20,000" in text and "pareto.png, budget 2,000" not in text
    assert png is not None and png.stat().st_size > 0


# -- the grid, against a stand-in launcher --------------------------------------------------------
FAKE_LAUNCHER = """
import argparse, csv, json, sys
from pathlib import Path

p = argparse.ArgumentParser()
for flag in ("--env", "--run-id", "--runs-dir", "--exploration", "--hyperparams", "--hyperparams-entry",
             "--train-mode", "--control-hz", "--torch-threads", "--actors"):
    p.add_argument(flag)
p.add_argument("--seed", type=int)
p.add_argument("--total-timesteps", type=int)
p.add_argument("--eval-every-steps", type=int)
p.add_argument("--eval-episodes", type=int)
p.add_argument("-e", "--exploration-param", action="append", default=[])
p.add_argument("-p", "--param", action="append", default=[])
p.add_argument("--quiet", action="store_true")
p.add_argument("--sync-at-reset", action="store_true")
a = p.parse_args()
with open(Path(a.runs_dir).parent / "calls.txt", "a") as log:
    log.write(json.dumps(sys.argv[1:]) + "\\n")
if a.seed == 7:
    sys.exit(3)
run = Path(a.runs_dir) / a.run_id
run.mkdir(parents=True)
base = {"gsde": 100.0, "ou": 50.0}[a.exploration]
(run / "summary.json").write_text(json.dumps({
    "num_timesteps": a.total_timesteps, "n_updates": a.total_timesteps, "counters": {"transport/lost": 0},
    "smoothness": {"train": {"continuity_cost": 1.0 + a.seed, "mean_abs_action_diff": 0.1, "episodes": 5}},
}))
with open(run / "evaluations.csv", "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["num_timesteps", "episodes", "mean_return", "std_return", "mean_continuity_cost",
                "mean_abs_action_diff"])
    for t in range(a.eval_every_steps, a.total_timesteps + 1, a.eval_every_steps):
        w.writerow([t, a.eval_episodes, base * t / a.total_timesteps + a.seed, 1.0, 0.5, 0.05])
"""


@pytest.mark.process
def test_grid_runs_resumes_and_reports(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from bench.smoothness import grid

    (tmp_path / "fake_launcher.py").write_text(FAKE_LAUNCHER)
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    monkeypatch.setattr(grid, "check_launcher", lambda module: None)
    out = tmp_path / "out"
    argv = [
        "--strategies",
        "gsde-8,ou",
        "--envs",
        "Pendulum-v1",
        "--seeds",
        "0,1",
        "--budget",
        "1500",
        "--out",
        str(out),
        "--nice",
        "0",
        "--jobs",
        "2",
        "--launcher-module",
        "fake_launcher",
        "-p",
        "policy_kwargs=dict(net_arch=[64, 64])",
    ]
    assert grid.main(argv) == 0
    calls = [json.loads(line) for line in (out / "calls.txt").read_text().splitlines()]
    assert len(calls) == 4
    gsde0 = next(c for c in calls if "Pendulum-v1__gsde-8__b1500__s0" in c)
    joined = " ".join(gsde0)
    assert "--exploration gsde -e sample_freq=8" in joined
    assert "--eval-every-steps 150 --eval-episodes 3" in joined and "--total-timesteps 1500" in joined
    assert "-p learning_starts=8" in joined and '-p train_freq=[1, "episode"]' in joined
    assert "-p gradient_steps=-1" in joined and "--sync-at-reset" in joined
    assert "-p policy_kwargs=dict(net_arch=[64, 64])" in joined and "n_timesteps" not in joined
    rows = collect.read_runs_csv(out / "runs.csv")
    assert [(r["strategy"], r["seed"], r["final_eval_return"], r["train_continuity_cost"]) for r in rows] == [
        ("ou", 0, 50.0, 1.0),
        ("ou", 1, 51.0, 2.0),
        ("gsde-8", 0, 100.0, 1.0),
        ("gsde-8", 1, 101.0, 2.0),
    ]
    assert all(r["n_evaluations"] == 10 and r["final_eval_episodes"] == 3 for r in rows)
    table = (out / "table.md").read_text()
    assert "| w/ gSDE-8 | **100** +/- 0 | 1.50 +/- 0.50 | 2 |" in table
    assert (out / "pareto.png").stat().st_size > 0
    # resume: nothing reruns; a new seed runs alone; other settings are refused
    assert grid.main([*argv[:5], "0,1,2", *argv[6:]]) == 0
    assert len((out / "calls.txt").read_text().splitlines()) == 6
    assert len(collect.read_runs_csv(out / "runs.csv")) == 6
    with pytest.raises(SystemExit, match="other settings"):
        grid.main([*argv, "-p", "batch_size=64"])
    # a failing run is reported, leaves no result, and the grid exits 1
    assert grid.main([*argv[:5], "7", *argv[6:]]) == 1
    assert not list((out / "results").glob("*__s7.json"))
    assert len(collect.read_runs_csv(out / "runs.csv")) == 6
    with pytest.raises(SystemExit):
        grid.main([*argv[:3], "NoSuchEnv-v0", *argv[4:]])
