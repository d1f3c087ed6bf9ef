"""Markdown RMSE tables grouped like the thesis's Tables 4.2 and 4.3."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np


class TableError(ValueError):
    """Rows that cannot be tabulated; the message names the row and the missing key."""


def _fmt(x: float, digits: int) -> str:
    return "—" if not math.isfinite(x) else f"{x:.{digits}f}"


def _key(row: Mapping[str, object], keys: Sequence[str], i: int) -> tuple[str, ...]:
    try:
        return tuple(str(row[k]) for k in keys)
    except KeyError as err:
        raise TableError(f"row {i} has no key {err.args[0]!r}: {dict(row)}") from None


def _value(row: Mapping[str, object], value: str, i: int) -> float:
    if value not in row:
        raise TableError(f"row {i} has no value column {value!r}: {dict(row)}")
    v = row[value]
    if not isinstance(v, int | float):
        raise TableError(f"row {i}, column {value!r}: not a number: {v!r}")
    return float(v)


def _stats(xs: list[float]) -> tuple[float, float, float, float, int]:
    """mean, sample std, median, max of the finite values, and their count."""
    a = np.asarray([x for x in xs if math.isfinite(x)])
    if a.size == 0:
        return math.nan, math.nan, math.nan, math.nan, 0
    std = float(np.std(a, ddof=1)) if a.size > 1 else math.nan
    return float(np.mean(a)), std, float(np.median(a)), float(np.max(a)), int(a.size)


def rmse_table(
    rows: Sequence[Mapping[str, object]],
    by: Sequence[str],
    *,
    value: str = "rmse_deg",
    digits: int = 2,
) -> str:
    """A markdown table of ``value`` grouped by the keys in ``by``.

    - one key: one line per group with n, mean, std, median, max;
    - two or more keys: a pivot like the thesis's Tables 4.2/4.3: the last key's values become columns
      (cell = mean over the rows in that cell), the other keys identify a line, and Mean and Std over
      that line's cells close it.

    Non-finite values (a failed run) are left out of the statistics but counted in a ``failed`` column,
    so a failure never silently improves a mean.

    Args:
        rows: one mapping per run, holding the ``by`` keys and ``value``.
        by: grouping keys, at least one.
        value: the numeric column to tabulate.
        digits: decimals shown.
    """
    if not by:
        raise TableError("by must name at least one key")
    groups: dict[tuple[str, ...], list[float]] = {}
    for i, row in enumerate(rows):
        groups.setdefault(_key(row, by, i), []).append(_value(row, value, i))
    if len(by) == 1:
        lines = [f"| {by[0]} | n | mean | std | median | max | failed |", "|---|---|---|---|---|---|---|"]
        for k, xs in groups.items():
            mean, std, med, mx, n = _stats(xs)
            shown = [_fmt(x, digits) for x in (mean, std, med, mx)]
            lines.append(f"| {k[0]} | {n} | {' | '.join(shown)} | {len(xs) - n} |")
        return "\n".join(lines)
    row_keys: list[tuple[str, ...]] = []
    col_keys: list[str] = []
    for k in groups:
        if k[:-1] not in row_keys:
            row_keys.append(k[:-1])
        if k[-1] not in col_keys:
            col_keys.append(k[-1])
    head = " / ".join(by[:-1]) + f" ╲ {by[-1]}"
    lines = [
        f"| {head} | {' | '.join(col_keys)} | Mean | Std | failed |",
        "|" + "---|" * (len(col_keys) + 4),
    ]
    for rk in row_keys:
        cells: list[str] = []
        means: list[float] = []
        failed = 0
        for ck in col_keys:
            xs = groups.get((*rk, ck), [])
            mean, _, _, _, n = _stats(xs)
            failed += len(xs) - n
            cells.append(_fmt(mean, digits) if xs else "")
            if n:
                means.append(mean)
        m, s, _, _, _ = _stats(means)
        lines.append(
            f"| {' / '.join(rk)} | {' | '.join(cells)} | {_fmt(m, digits)} | {_fmt(s, digits)} | {failed} |"
        )
    return "\n".join(lines)
