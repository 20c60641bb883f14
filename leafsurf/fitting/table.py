"""The seed's Table 1: points needed for 5 % and 1 % accuracy, LIN and CUB, per scan."""

from __future__ import annotations

import os
from typing import Sequence

from .fit import fit_leaf, parse_accuracy

__all__ = ["leaf_table", "format_table"]


def leaf_table(scans: Sequence[str | os.PathLike], *, accuracies: Sequence = ("5%", "1%"),
               methods: Sequence[str] = ("lin", "cub"), clean: bool = True,
               rules: Sequence[str] = ("max", "denoised"), frame: str = "auto") -> list[dict]:
    """One row per scan: total points, initial points, the noise estimate (RMS in scan units
    and % of the z-range, and the robust sigma), and the number of selected points for each (rule, method, accuracy).
    The seed's maximum-error rule comes first. A scan that cannot be fitted gets its error
    message in ``row['error']`` and the error's class name in ``row['error_type']``
    (``'ScanReadError'``: the file could not be read; ``'FittingError'``: it cannot be fitted
    as asked, e.g. a folded leaf in the plane frame)."""
    rows = []
    for scan in scans:
        row: dict = {"scan": os.path.basename(os.fspath(scan))}
        try:
            for rule in rules:
                for method in methods:
                    for acc in accuracies:
                        fit = fit_leaf(scan, method=method, accuracy=acc, rule=rule,
                                       clean=clean, frame=frame)
                        noise = fit.extra["noise"]
                        row.update(points=fit.stats["n_scan_points"],
                                   initial=fit.stats["n_initial"],
                                   noise=round(noise["rms"], 4),
                                   noise_pct=round(noise["rms_percent"], 2),
                                   noise_sigma=round(noise["sigma"], 4),
                                   frame=type(fit.frame).__name__.replace("Frame", "").lower())
                        key = f"{rule}_{method}_{100 * parse_accuracy(acc):g}%"
                        row[key] = fit.stats["n_points"]
        except Exception as exc:   # noqa: BLE001 - reported per row, the table goes on
            from .._errors import LeafsurfError
            if not isinstance(exc, LeafsurfError):
                raise
            row["error"] = str(exc)
            row["error_type"] = type(exc).__name__
        rows.append(row)
    return rows


def format_table(rows: list[dict]) -> str:
    """A plain-text table of :func:`leaf_table` rows."""
    keys = ["scan", "frame", "points", "initial", "noise", "noise_pct", "noise_sigma"]
    for r in rows:
        keys += [k for k in r if k not in keys and k not in ("error", "error_type")]
    head = [k.replace("denoised_", "dn_") for k in keys]
    lines = ["  ".join(f"{k:>20s}" if i == 0 else f"{k:>9s}" for i, k in enumerate(head))]
    for r in rows:
        if "error" in r:
            lines.append(f"{r['scan']:>20s}  not fitted: {r['error']}")
            continue
        lines.append("  ".join(f"{str(r.get(k, '')):>20s}" if i == 0 else f"{str(r.get(k, '')):>9s}"
                               for i, k in enumerate(keys)))
    lines.append("noise: RMS vertical distance to a local quadric over 12 neighbours (scan units, "
                 "tails included; noise_sigma: its robust core); max_*: the seed's rule; dn_*: "
                 "max against the denoised surface")
    return "\n".join(lines)
