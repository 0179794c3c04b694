"""Smoothness benchmark: return vs continuity cost of SAC under each exploration strategy.

The grid {strategy} x {env} x {seed} of the paper's section "Compromise Between Smoothness and
Performance" (its table "Detailed return and continuity cost results for SAC" and its Pareto figure),
run through `steady-local` at a chosen budget.

    python -m bench.smoothness --help            # run (or resume) a grid, then write the report
    python -m bench.smoothness.report DIR        # report alone over DIR/runs.csv

Files, one job each: `strategies.py` (strategy names -> launcher flags, labels, order), `settings.py`
(hyperparameters and the evaluation protocol scaled to the budget), `collect.py` (one run directory ->
one runs.csv row), `grid.py` (runs the grid), `report.py` (runs.csv -> table.md + pareto.png),
`sac_pybullet.yml` (the RL Zoo SAC entries the runs train with).
"""
