"""Every grass scan in ``../shared/leaf-scans/`` (the maize seedling's three leaves) fitted at
1 %, LIN and CUB, with the default rule, by the whole ``leafsurf fit`` command from a cold
process, as a user runs it (issue 20's measurement).

Run from the repository root (``../shared`` beside the checkout)::

    python benchmarks/bench_grass.py [--methods lin cub] [--scans NAME ...]

Per scan and method: the fitted points, the frame the fit chose (and the other frame's
points and 3D RMS where both were fitted), the 3D RMS distance from the blade's points over
their median spacing, the vertical RMS over the noise RMS, the noise as % of the z-range,
the points kept as creases, and the wall and user CPU seconds of the command (numba's cache
warm). A scan that is refused (the rolled youngest leaf) is listed with the first line of its
message. Records into ``benchmarks/results/bench_grass.md``; never asserts.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from _results import user_env, write_results

REPO = Path(__file__).resolve().parents[1]
SCANS = REPO.parent / "shared" / "leaf-scans"
GRASS = ("maize_4dplantreg_0313_leaf1", "maize_4dplantreg_0313_leaf2",
         "maize_4dplantreg_0313_leaf3")


def run(scan: Path, method: str, out: Path) -> tuple[dict | None, str, float, float]:
    """(summary or None, first line of the error, wall s, user CPU s) of one cold fit."""
    cmd = [sys.executable, "-m", "leafsurf", "fit", str(scan), "--method", method,
           "--accuracy", "1%", "--json", "-o", str(out)]
    env = user_env(REPO)
    t0 = os.times()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO)
    t1 = os.times()
    wall, user = t1.elapsed - t0.elapsed, t1.children_user - t0.children_user
    if proc.returncode:
        lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
        return None, (lines[0] if lines else f"exit code {proc.returncode}"), wall, user
    summary = json.loads(proc.stdout)
    extra = json.loads(out.read_text()).get("extra", {})
    summary["frame_comparison"] = extra.get("frame_comparison")
    summary.setdefault("crease_points", extra.get("n_crease_points"))
    return summary, "", wall, user


def row(name: str, n: int, method: str, s: dict | None, err: str, wall: float,
        user: float) -> list[str]:
    short = name.replace("maize_4dplantreg_0313_", "maize ")
    if s is None:
        return [short, f"{n:,}", method.upper(), "refused", "", "", "", "", "", "",
                f"{wall:.1f} ({user:.1f})", err[:160]]
    fr = s["frame"]["name"]
    other = (s.get("frame_comparison") or {}).get("other")
    alt = "" if other is None else (f"{other['kind']}: {other['n_points']} points, "
                                    f"{other['rms_3d_over_spacing']:.2f}x")
    return [short, f"{n:,}", method.upper(), str(s["n_points"]), fr,
            f"{s['rms_3d_over_spacing']:.2f}", f"{s['rms_over_noise']:.2f}",
            f"{s['noise']['rms_percent']:.2f}", str(s.get("crease_points") or 0), alt,
            f"{wall:.1f} ({user:.1f})", ""]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--methods", nargs="+", default=["lin", "cub"], choices=("lin", "cub"))
    ap.add_argument("--scans", nargs="+", default=list(GRASS))
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for name in args.scans:
            scan = SCANS / f"{name}.xyz"
            n = sum(1 for ln in scan.open() if ln.strip() and not ln.startswith("#"))
            for method in args.methods:
                s, err, wall, user = run(scan, method, Path(d) / f"{name}_{method}.json")
                rows.append(row(name, n, method, s, err, wall, user))
                print(" | ".join(rows[-1]), flush=True)
    write_results("bench_grass", "The grass scans fitted at 1 %",
                  ["scan", "points", "method", "fitted points", "frame", "3D RMS / spacing",
                   "RMS / noise", "noise (% z-range)", "crease points", "other frame",
                   "wall s (user s)", "refused because"], rows,
                  notes="Each fit is `python -m leafsurf fit SCAN --method M --accuracy 1% "
                        "--json` in a new process (default rule, frame chosen by the fit), "
                        "numba's cache warm. 3D RMS over the median spacing of the blade's "
                        "points; RMS / noise: vertical RMS from the raw points over the noise "
                        "RMS (12-neighbour quadric).")


if __name__ == "__main__":
    main()
