"""The seed's Table 1: points needed for 5 % and 1 % accuracy, LIN and CUB, per scan."""

from __future__ import annotations

import os
from typing import Sequence

from .fit import fit_leaf, parse_accuracy

__all__ = ["leaf_table", "format_table"]


def leaf_table(scans: Sequence[str | os.PathLike], *, accuracies: Sequence = ("5%", "1%"),
               methods: Sequence[str] = ("lin", "cub"), clean: bool = True,
               rule: str = "max") -> list[dict]:
    """One row per scan: total points, initial points, and the number of selected points
    for each (method, accuracy), with the seed's maximum-error rule by default. A scan that
    cannot be fitted gets its error message in ``row['error']``."""
    rows = []
    for scan in scans:
        row: dict = {"scan": os.path.basename(os.fspath(scan))}
        try:
            for method in methods:
                for acc in accuracies:
                    fit = fit_leaf(scan, method=method, accuracy=acc, rule=rule, clean=clean)
                    row["points"] = fit.stats["n_scan_points"]
                    row["initial"] = fit.stats["n_initial"]
                    row[f"{method}_{100 * parse_accuracy(acc):g}%"] = fit.stats["n_points"]
        except Exception as exc:   # noqa: BLE001 - reported per row, the table goes on
            from ._errors import LeafsurfError
            if not isinstance(exc, LeafsurfError):
                raise
            row["error"] = str(exc)
        rows.append(row)
    return rows


def format_table(rows: list[dict]) -> str:
    """A plain-text table of :func:`leaf_table` rows."""
    keys = ["scan", "points", "initial"]
    for r in rows:
        keys += [k for k in r if k not in keys and k != "error"]
    lines = ["  ".join(f"{k:>16s}" if i == 0 else f"{k:>9s}" for i, k in enumerate(keys))]
    for r in rows:
        if "error" in r:
            lines.append(f"{r['scan']:>16s}  not fitted: {r['error']}")
            continue
        lines.append("  ".join(f"{str(r.get(k, '')):>16s}" if i == 0 else f"{str(r.get(k, '')):>9s}"
                               for i, k in enumerate(keys)))
    return "\n".join(lines)
