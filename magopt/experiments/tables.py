r"""Plain tables: aligned text tables for the terminal and CSV files.

Shared by the command line (``magopt run``, ``magopt sweep``), the demo and
the sweep figures.

Examples
--------
>>> from magopt.experiments.tables import format_table
>>> print("\n".join(format_table(["planner", "steps"], [["goal", "30"], ["dp", "41"]])))
| planner | steps |
|---------|-------|
| goal    | 30    |
| dp      | 41    |
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from magopt._atomic import atomic_open

__all__ = ["RUN_COLUMNS", "format_table", "run_table", "write_csv"]

#: Columns of :func:`run_table`: summary key (:meth:`magopt.sim.closed_loop.Run.summary`), header, format.
RUN_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("mean_cov_trace", "mean tr(P) [m^2]", "{:.4f}"),
    ("rmse", "RMSE [m]", "{:.3f}"),
    ("entropy_reduction", "H0-Hend [nat]", "{:+.2f}"),
    ("reached", "reached", "{}"),
    ("steps", "steps", "{}"),
    ("path_length", "path [m]", "{:.2f}"),
    ("mean_plan_time_s", "plan [ms]", "{:.2f}"),
    ("planner_failures", "fails", "{}"),
)


def format_table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """Lay out a table of strings with aligned columns (Markdown pipe syntax).

    Parameters
    ----------
    head : sequence of str
        Column headers.
    rows : sequence of sequence of str
        Cells, ``len(head)`` per row.

    Returns
    -------
    list of str
        The header line, the rule and one line per row.
    """
    widths = [max(len(str(x)) for x in col) for col in zip(head, *rows, strict=True)]
    lines = ["| " + " | ".join(str(h).ljust(w) for h, w in zip(head, widths, strict=True)) + " |",
             "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    lines += ["| " + " | ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True)) + " |" for r in rows]
    return lines


def _cell(key: str, fmt: str, value: Any) -> str:
    if key == "mean_plan_time_s":
        value = 1e3 * float(value)
    return fmt.format(value)


def run_table(rows: Sequence[tuple[str, Mapping[str, Any]]]) -> list[str]:
    """Lay out run summaries, one row per label, in the columns of :data:`RUN_COLUMNS`.

    Parameters
    ----------
    rows : sequence of (str, mapping)
        A label (the planner) and a :meth:`~magopt.sim.closed_loop.Run.summary`
        (or means of several); plan time in s, shown in ms. A run that ended for a
        reason other than the goal or the step limit shows it beside ``reached``
        (``False (left_map)``: the true vehicle left the map).

    Returns
    -------
    list of str
        The table's lines (:func:`format_table`).
    """
    head = ["planner"] + [c[1] for c in RUN_COLUMNS]
    body = [[lab] + [_reached(s) if k == "reached" else _cell(k, f, s[k]) for k, _, f in RUN_COLUMNS]
            for lab, s in rows]
    return format_table(head, body)


def _reached(summary: Mapping[str, Any]) -> str:
    """``reached``, with the termination when the run stopped early for another reason (e.g. ``left_map``)."""
    text = str(summary["reached"])
    term = summary["termination"] if "termination" in summary else None
    if term is not None and term not in ("goal", "steps") and summary["reached"] is not True:
        text += f" ({term})"
    return text


def write_csv(cols: Mapping[str, Sequence[Any]], path: Path) -> None:
    """Write columns of equal length as a CSV file (header row first; the folder is created).

    Parameters
    ----------
    cols : mapping of str to sequence
        Column name to values.
    path : Path
        The file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(cols)
    with atomic_open(path, "w", newline="") as fh:  # nothing partial on a full disk
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*(cols[n] for n in names), strict=True):
            w.writerow(row)
