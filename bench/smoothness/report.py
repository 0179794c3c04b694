"""runs.csv -> table.md (the paper's results table) and pareto.png (normalized return vs C_train).

    python -m bench.smoothness.report DIR [--budget STEPS] [--normalize best|minmax]

reads DIR/runs.csv (written by `python -m bench.smoothness`) and writes DIR/table.md and
DIR/pareto.png. Nothing is rerun.

Figures, per (budget, env, strategy), over the seeds present (n):

* Return: mean over seeds of the final evaluation return (the mean deterministic return of the
  last evaluation of the run), +/- standard error = sample standard deviation (n - 1) / sqrt(n);
* C_train: mean over seeds of the run's training continuity cost, +/- standard error likewise.
  (The paper: "the average score over 10 runs together with the average continuity cost during
  training and their standard error".)
* Bold, as the paper's table: the best mean of a column (highest return, lowest C_train) and every
  mean not significantly different from it, only where at least one strategy is significantly
  different; "significantly" is a two-sided Welch t-test at p < 0.05 on the per-seed values (which
  needs n >= 2 on both sides).
* Normalized return (pareto.png): the paper does not say how its figure normalizes. Here, per env
  and budget, with ``best`` the highest strategy mean return: ``return / best`` when ``best > 0``
  (1.0 = the best strategy; standard errors divided by the same number), and min-max over the
  strategy means (``(return - worst) / (best - worst)``) when ``best <= 0``, as on Pendulum or
  early in training, where a ratio would flip the order. ``--normalize minmax`` uses min-max for
  every env. The "all envs" panel averages the normalized return and C_train of the strategies run
  on every env, standard errors combined as sqrt(sum SE^2) / n_envs.
"""

from __future__ import annotations

import argparse
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .collect import read_runs_csv
from .strategies import label, sort_key

ENV_ORDER = ("HalfCheetahBulletEnv-v0", "AntBulletEnv-v0", "HopperBulletEnv-v0", "Walker2DBulletEnv-v0")
"""The paper's column order; other envs follow, alphabetically."""
SIGNIFICANCE = 0.05


@dataclass(frozen=True)
class Stat:
    """Mean, sample standard deviation and standard error of per-seed values (NaN where undefined)."""

    n: int
    mean: float
    std: float
    se: float

    @classmethod
    def of(cls, values: Sequence[float]) -> Stat:
        vals = [v for v in values if not math.isnan(v)]
        n = len(vals)
        if n == 0:
            return cls(0, math.nan, math.nan, math.nan)
        if n == 1:
            return cls(1, vals[0], math.nan, math.nan)
        std = statistics.stdev(vals)
        return cls(n, statistics.fmean(vals), std, std / math.sqrt(n))


@dataclass(frozen=True)
class Cell:
    """One (budget, env, strategy): its seeds and the statistics of its runs."""

    budget: int
    env: str
    strategy: str
    seeds: tuple[int, ...]
    ret: Stat
    c_train: Stat
    c_eval: Stat
    diff_train: Stat
    diff_eval: Stat
    wall_s: Stat
    steps_per_s: Stat
    lost: int
    eval_episodes: tuple[int, ...]
    n_evaluations: tuple[int, ...]


@dataclass(frozen=True)
class Point:
    """One marker of pareto.png."""

    strategy: str
    norm: float
    norm_se: float
    c_train: float
    c_se: float


def env_order(envs: set[str]) -> list[str]:
    known = [e for e in ENV_ORDER if e in envs]
    return known + sorted(envs - set(ENV_ORDER))


def aggregate(rows: list[dict[str, Any]]) -> dict[tuple[int, str, str], Cell]:
    """Group runs by (budget, env, strategy); a (budget, env, strategy, seed) seen twice counts once
    (the last row wins)."""
    groups: dict[tuple[int, str, str], dict[int, dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["budget"], row["env"], row["strategy"]), {})[row["seed"]] = row
    cells: dict[tuple[int, str, str], Cell] = {}
    for key, by_seed in groups.items():
        runs = [by_seed[s] for s in sorted(by_seed)]

        def stat(column: str, runs: list[dict[str, Any]] = runs) -> Stat:
            return Stat.of([float(r[column]) for r in runs])

        cells[key] = Cell(
            budget=key[0],
            env=key[1],
            strategy=key[2],
            seeds=tuple(sorted(by_seed)),
            ret=stat("final_eval_return"),
            c_train=stat("train_continuity_cost"),
            c_eval=stat("eval_continuity_cost"),
            diff_train=stat("train_mean_abs_action_diff"),
            diff_eval=stat("eval_mean_abs_action_diff"),
            wall_s=stat("wall_s"),
            steps_per_s=stat("steps_per_s"),
            lost=int(sum(0 if math.isnan(r["lost_transitions"]) else r["lost_transitions"] for r in runs)),
            eval_episodes=tuple(sorted({int(r["final_eval_episodes"]) for r in runs})),
            n_evaluations=tuple(sorted({int(r["n_evaluations"]) for r in runs})),
        )
    return cells


def _welch_p(a: Stat, b: Stat) -> float:
    """Two-sided Welch t-test p-value from summary statistics (NaN when either n < 2)."""
    if a.n < 2 or b.n < 2:
        return math.nan
    if a.std == 0 and b.std == 0:
        return 1.0 if a.mean == b.mean else 0.0
    from scipy.stats import ttest_ind_from_stats

    result = ttest_ind_from_stats(a.mean, a.std, a.n, b.mean, b.std, b.n, equal_var=False)
    return float(result.pvalue)


def highlighted(stats: dict[str, Stat], higher_is_better: bool) -> set[str]:
    """Strategies to print in bold in one column: the best mean and those not significantly different
    from it, or none when no strategy differs significantly from the best (or the best has n < 2)."""
    present = {s: st for s, st in stats.items() if st.n > 0 and not math.isnan(st.mean)}
    if len(present) < 2:
        return set()
    sign = 1.0 if higher_is_better else -1.0
    best = max(present, key=lambda s: sign * present[s].mean)
    if present[best].n < 2:
        return set()
    tied, differs = {best}, False
    for name, st in present.items():
        if name == best:
            continue
        p = _welch_p(present[best], st)
        if math.isnan(p):
            continue
        if p < SIGNIFICANCE:
            differs = True
        else:
            tied.add(name)
    return tied if differs else set()


def _fmt(value: float, digits: int) -> str:
    return "n/a" if math.isnan(value) else f"{value:.{digits}f}"


def cell_text(stat: Stat, digits: int, bold: bool) -> str:
    """`mean +/- se` as the paper writes it, the mean in bold when highlighted."""
    if stat.n == 0:
        return "-"
    mean = _fmt(stat.mean, digits)
    return f"{f'**{mean}**' if bold else mean} +/- {_fmt(stat.se, digits)}"


def normalized(cells: list[Cell], method: str) -> tuple[dict[str, tuple[float, float]], str]:
    """Normalized (return, SE) per strategy for the cells of one (budget, env), and a description."""
    means = {c.strategy: c.ret.mean for c in cells if c.ret.n > 0}
    if not means:
        return {}, "no runs"
    best, worst = max(means.values()), min(means.values())
    out: dict[str, tuple[float, float]] = {}
    if method == "best" and best > 0:
        for c in cells:
            if c.strategy in means:
                out[c.strategy] = (c.ret.mean / best, c.ret.se / best)
        return out, f"return / {best:.1f} (best strategy mean)"
    span = best - worst
    for c in cells:
        if c.strategy in means:
            out[c.strategy] = ((c.ret.mean - worst) / span, c.ret.se / span) if span > 0 else (1.0, math.nan)
    return out, f"min-max: (return - ({worst:.1f})) / ({best:.1f} - ({worst:.1f}))"


def pareto_points(
    cells: dict[tuple[int, str, str], Cell], budget: int, envs: list[str], method: str
) -> tuple[dict[str, list[Point]], dict[str, str]]:
    """Markers per panel (each env, then "all envs" when there are several) and each env's
    normalization."""
    panels: dict[str, list[Point]] = {}
    notes: dict[str, str] = {}
    for env in envs:
        env_cells = sorted(
            (c for (b, e, _), c in cells.items() if b == budget and e == env),
            key=lambda c: sort_key(c.strategy),
        )
        norm, notes[env] = normalized(env_cells, method)
        panels[env] = [
            Point(c.strategy, norm[c.strategy][0], norm[c.strategy][1], c.c_train.mean, c.c_train.se)
            for c in env_cells
            if c.strategy in norm
        ]
    if len(envs) > 1:
        common = set.intersection(*({p.strategy for p in panels[e]} for e in envs))
        combined = []
        for strategy in sorted(common, key=sort_key):
            pts = [next(p for p in panels[e] if p.strategy == strategy) for e in envs]
            k = len(pts)
            combined.append(
                Point(
                    strategy,
                    statistics.fmean(p.norm for p in pts),
                    math.sqrt(sum(p.norm_se**2 for p in pts)) / k,
                    statistics.fmean(p.c_train for p in pts),
                    math.sqrt(sum(p.c_se**2 for p in pts)) / k,
                )
            )
        panels["all envs"] = combined
    return panels, notes


def _ints(values: tuple[int, ...]) -> str:
    return "/".join(str(v) for v in values)


def render_table(
    rows: list[dict[str, Any]], *, pareto_budget: int | None = None, method: str = "best"
) -> str:
    """table.md: per budget, the paper's layout (a row per strategy, Return and C_train per env, plus
    n seeds), then the numbers behind pareto.png and per-run details."""
    cells = aggregate(rows)
    budgets = sorted({b for b, _, _ in cells})
    if not budgets:
        return "# Smoothness benchmark\n\nNo runs in runs.csv.\n"
    plot_budget = pareto_budget if pareto_budget is not None else budgets[-1]
    out = ["# Smoothness benchmark: SAC return and continuity cost per exploration strategy", ""]
    for budget in budgets:
        envs = env_order({e for b, e, _ in cells if b == budget})
        strategies = sorted({s for b, _, s in cells if b == budget}, key=sort_key)
        out += [f"## Budget {budget:,} steps", ""]
        header = ["SAC"]
        for env in envs:
            header += [f"{env} Return ↑", "C<sub>train</sub> ↓", "n"]
        out += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        bold_ret: dict[str, set[str]] = {}
        bold_c: dict[str, set[str]] = {}
        for env in envs:
            here = {s: cells[(budget, env, s)] for s in strategies if (budget, env, s) in cells}
            bold_ret[env] = highlighted({s: c.ret for s, c in here.items()}, higher_is_better=True)
            bold_c[env] = highlighted({s: c.c_train for s, c in here.items()}, higher_is_better=False)
        for strategy in strategies:
            line = [label(strategy)]
            for env in envs:
                cell = cells.get((budget, env, strategy))
                if cell is None:
                    line += ["-", "-", "0"]
                    continue
                line += [
                    cell_text(cell.ret, 0, strategy in bold_ret[env]),
                    cell_text(cell.c_train, 2, strategy in bold_c[env]),
                    str(cell.ret.n),
                ]
            out.append("| " + " | ".join(line) + " |")
        here_cells = [c for (b, _, _), c in cells.items() if b == budget]
        episodes = tuple(sorted({e for c in here_cells for e in c.eval_episodes}))
        evaluations = tuple(sorted({e for c in here_cells for e in c.n_evaluations}))
        out += [
            "",
            "Mean +/- standard error (sample std / sqrt(n)) over n seeds, "
            f"{budget:,} training steps per run. "
            f"Return: mean deterministic return of mu(s) over the {_ints(episodes)} episodes of the last "
            f"of a run's {_ints(evaluations)} evaluations. C<sub>train</sub>: continuity cost "
            "100 E[((a<sub>t+1</sub> - a<sub>t</sub>) / Δ<sub>max</sub>)<sup>2</sup>] averaged over "
            "the run's training episodes (warm-up included). Bold: the best mean of a column and the "
            f"means not significantly different from it (Welch t-test, p >= {SIGNIFICANCE}), only where "
            "some strategy differs significantly. n/a: fewer than 2 seeds.",
            "",
        ]
        if budget == plot_budget:
            out += _pareto_section(cells, budget, envs, method)
        out += _details_section(cells, budget, envs, strategies)
    return "\n".join(out).rstrip() + "\n"


def _pareto_section(
    cells: dict[tuple[int, str, str], Cell], budget: int, envs: list[str], method: str
) -> list[str]:
    panels, notes = pareto_points(cells, budget, envs, method)
    out = [
        f"### Normalized return vs C<sub>train</sub> (pareto.png, budget {budget:,})",
        "",
        "| panel | SAC | normalized return | C<sub>train</sub> |",
        "|---|---|---|---|",
    ]
    for panel, points in panels.items():
        for p in points:
            out.append(
                f"| {panel} | {label(p.strategy)} | {_fmt(p.norm, 3)} +/- {_fmt(p.norm_se, 3)} | "
                f"{_fmt(p.c_train, 2)} +/- {_fmt(p.c_se, 2)} |"
            )
    out += [
        "",
        "Normalization (the paper does not state its own): "
        + "; ".join(f"{env}: {note}" for env, note in notes.items())
        + ".",
    ]
    if len(envs) > 1:
        out[-1] += (
            " all envs: mean over envs of the strategies run on every env, SE = sqrt(sum SE<sup>2</sup>)"
            " / n_envs."
        )
    return [*out, ""]


def _details_section(
    cells: dict[tuple[int, str, str], Cell], budget: int, envs: list[str], strategies: list[str]
) -> list[str]:
    out = [
        f"### Per-run details (budget {budget:,})",
        "",
        "| env | SAC | seeds | C<sub>eval</sub> (final) | mean abs Δa train | mean abs Δa eval (final) "
        "| wall s per run | env steps/s | lost transitions |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for env in envs:
        for strategy in strategies:
            c = cells.get((budget, env, strategy))
            if c is None:
                continue
            out.append(
                f"| {env} | {label(strategy)} | {','.join(map(str, c.seeds))} | "
                f"{cell_text(c.c_eval, 2, False)} | "
                f"{cell_text(c.diff_train, 3, False)} | {cell_text(c.diff_eval, 3, False)} | "
                f"{_fmt(c.wall_s.mean, 0)} | {_fmt(c.steps_per_s.mean, 1)} | {c.lost} |"
            )
    return [*out, ""]


MARKERS = ("o", "s", "^", "v", "D", "P", "X", "*", "<", ">", "h")


def plot_pareto(
    rows: list[dict[str, Any]], path: Path, *, budget: int | None = None, method: str = "best"
) -> Path:
    """pareto.png: one panel per env (and "all envs"), one marker per strategy with SE error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells = aggregate(rows)
    budgets = sorted({b for b, _, _ in cells})
    if not budgets:
        raise ValueError("no runs to plot")
    budget = budget if budget is not None else budgets[-1]
    envs = env_order({e for b, e, _ in cells if b == budget})
    panels, _ = pareto_points(cells, budget, envs, method)
    strategies = sorted({p.strategy for pts in panels.values() for p in pts}, key=sort_key)
    colors = plt.get_cmap("tab10")
    fig, axes = plt.subplots(1, len(panels), figsize=(max(4.4 * len(panels), 6.0), 4.2), squeeze=False)
    for ax, (panel, points) in zip(axes[0], panels.items(), strict=True):
        for p in points:
            i = strategies.index(p.strategy)
            ax.errorbar(
                p.c_train,
                p.norm,
                xerr=0.0 if math.isnan(p.c_se) else p.c_se,
                yerr=0.0 if math.isnan(p.norm_se) else p.norm_se,
                fmt=MARKERS[i % len(MARKERS)],
                color=colors(i % 10),
                markersize=7,
                capsize=3,
                label=label(p.strategy),
            )
        ax.set_title(panel, fontsize=10)
        ax.set_xlabel("continuity cost C_train (lower: smoother)")
        ax.grid(alpha=0.3)
        ax.margins(0.15)
    axes[0][0].set_ylabel("normalized return")
    handles, labels = axes[0][0].get_legend_handles_labels()
    for ax in axes[0][1:]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 7), fontsize=8, frameon=False)
    fig.suptitle(
        f"SAC: normalized return vs training continuity cost\n{budget:,} steps, mean +/- SE over seeds",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.1, 1, 0.93))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_report(
    out_dir: Path, *, budget: int | None = None, method: str = "best", runs_csv: Path | None = None
) -> tuple[Path, Path | None]:
    """table.md and pareto.png in out_dir from runs_csv (default out_dir/runs.csv). The PNG is not
    written (None) when runs.csv has no run."""
    rows = read_runs_csv(runs_csv or out_dir / "runs.csv")
    table = out_dir / "table.md"
    out_dir.mkdir(parents=True, exist_ok=True)
    table.write_text(render_table(rows, pareto_budget=budget, method=method))
    if not rows:
        return table, None
    return table, plot_pareto(rows, out_dir / "pareto.png", budget=budget, method=method)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m bench.smoothness.report",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("dir", type=Path, help="folder with runs.csv; table.md and pareto.png go there")
    parser.add_argument("--budget", type=int, default=None, help="budget plotted (default: the largest)")
    parser.add_argument("--normalize", choices=("best", "minmax"), default="best")
    args = parser.parse_args(argv)
    if not (args.dir / "runs.csv").exists():
        parser.error(f"{args.dir / 'runs.csv'} does not exist")
    table, png = write_report(args.dir, budget=args.budget, method=args.normalize)
    print(table.read_text())
    print(f"wrote {table}" + (f" and {png}" if png else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
