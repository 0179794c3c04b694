"""Aligned plain-text tables: a header row, two spaces between columns, numbers right-aligned."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any


def show(value: Any) -> str:
    """A cell's text: ``-`` for missing values, ``yes``/``no`` for booleans, compact floats."""
    if value is None or value == "":
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        if abs(value) >= 1e15:
            return f"{value:.3e}"
        if value.is_integer() or abs(value) >= 1e4:
            return f"{value:.0f}"  # steps (floats after downsampling) and large counts in full
        return f"{value:.4g}"
    return str(value)


def show_time(value: Any) -> str:
    """An ISO 8601 timestamp as ``YYYY-MM-DD HH:MM:SS`` in local time (a naive one is shown as is)."""
    if not isinstance(value, str) or not value:
        return show(value)
    try:
        moment = datetime.fromisoformat(value.replace("Z", "+00:00"))
    except ValueError:
        return value
    if moment.tzinfo is not None:
        moment = moment.astimezone()
    return moment.strftime("%Y-%m-%d %H:%M:%S")


def show_bytes(value: Any) -> str:
    """A byte count with a binary unit (``1.5 MiB``)."""
    if not isinstance(value, int | float) or isinstance(value, bool):
        return show(value)
    size = float(value)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if abs(size) < 1024 or unit == "GiB":
            return f"{int(size)} B" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1024
    raise AssertionError("unreachable")


@dataclass(frozen=True)
class Column:
    """One column: the row key it shows, its header, and how a value becomes text."""

    key: str
    header: str
    render: Callable[[Any], str] = show
    numeric: bool = False
    """Right-align (numbers)."""


def format_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[Column]) -> str:
    """Render ``rows`` as a table; a key missing from a row shows as ``-``."""
    cells = [[column.header for column in columns]]
    cells += [[column.render(row.get(column.key)) for column in columns] for row in rows]
    widths = [max(len(line[i]) for line in cells) for i in range(len(columns))]
    lines = []
    for line in cells:
        parts = [
            text.rjust(width) if column.numeric else text.ljust(width)
            for text, width, column in zip(line, widths, columns, strict=True)
        ]
        lines.append("  ".join(parts).rstrip())
    return "\n".join(lines)


def format_fields(pairs: Sequence[tuple[str, str]]) -> str:
    """``key: value`` lines with the values aligned."""
    width = max((len(key) for key, _ in pairs), default=0)
    return "\n".join(f"{key + ':':<{width + 1}} {value}" for key, value in pairs)
