"""`python -m bench.smoothness`: run (or resume) the grid, then write runs.csv, table.md, pareto.png."""

from __future__ import annotations

from .grid import main

raise SystemExit(main())
