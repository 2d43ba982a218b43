"""The reports' table writer: DataFrames as GitHub markdown, numbers and p-values as the reports write them."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from sb3_kwta.paper.stats import p_text


def markdown_table(df: pd.DataFrame, floatfmt: str = ".4g") -> str:
    """A DataFrame as a GitHub markdown table (no tabulate dependency)."""

    def cell(v: Any) -> str:
        if isinstance(v, (float, np.floating)):
            return "n/a" if not np.isfinite(v) else format(v, floatfmt)
        return str(v)

    head = "| " + " | ".join(map(str, df.columns)) + " |"
    rule = "|" + "|".join("---" for _ in df.columns) + "|"
    body = ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join([head, rule, *body])


def mean_sem_cells(table: pd.DataFrame, metric: str, scale: float = 1.0, fmt: str = ".3g") -> list[str]:
    """``metric``'s ``<metric>_mean`` and ``<metric>_sem`` columns as ``mean ± s.e.m.`` cells."""
    m, s = table.get(f"{metric}_mean"), table.get(f"{metric}_sem")
    if m is None:
        return ["n/a"] * len(table)
    out = []
    for mv, sv in zip(m, s):
        if not np.isfinite(mv):
            out.append("n/a")
        elif not np.isfinite(sv):
            out.append(format(mv * scale, fmt))
        else:
            out.append(f"{format(mv * scale, fmt)} ± {format(sv * scale, fmt)}")
    return out


def number_text(v: Any, fmt: str = ".3g") -> str:
    """A number as a table cell (``n/a`` when undefined); anything else as its text."""
    if isinstance(v, (float, np.floating)):
        return "n/a" if not np.isfinite(v) else format(v, fmt)
    return str(v)


def p_value_text(p: float) -> str:
    """``0.042``, ``< 0.001`` or ``n/a``: a p-value as a table cell."""
    return p_text(p).removeprefix("= ")
