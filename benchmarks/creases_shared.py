"""The eight shared scans keep their denoised surfaces with the line features on (issue 20,
item 3): each scan's height-field data as ``fit_leaf``'s default fit denoises it (captured
by wrapping :func:`leafsurf.fitting.denoise.denoise` and stopping the fit there), denoised
with ``creases=True`` (the default) and ``creases=False``; prints the feature points and
whether the heights are identical (exit status 1 if one of the eight's is not). A cheap stand-in for benchmarks/bench_noisy.py (about a
minute instead of five): identical heights give identical fits.

Run:  python benchmarks/creases_shared.py [more scan names in ../shared/leaf-scans]
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

SCANS = ("soybean_ando_1", "soybean_ando_2", "soybean_ando_3", "soybean_ando_4",
         "sugarbeet_ando_1", "sugarbeet_ando_2", "sugarbeet_ando_3", "sugarbeet_ando_4")


class _Stop(Exception):
    """Raised by the wrapper once the fit's denoiser input is captured."""


def fit_input(path: str) -> tuple[np.ndarray, dict]:
    """The (n, 3) height-field data and keyword arguments the default fit denoises."""
    import leafsurf.fitting.denoise as dn
    from leafsurf.fitting.fit import fit_leaf

    got = []
    real = dn.denoise

    def capture(data, **kw):
        got.append((np.array(data, float), kw))
        raise _Stop

    dn.denoise = capture
    try:
        fit_leaf(path)
    except _Stop:
        pass
    finally:
        dn.denoise = real
    data, kw = got[0]
    return data, {k: v for k, v in kw.items() if k != "creases"}


def main(argv=None) -> int:
    from leafsurf.fitting.denoise import denoise

    scan_dir = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared",
                            "leaf-scans")
    names = list(SCANS) + list(argv if argv is not None else sys.argv[1:])
    changed = 0
    for name in names:
        data, kw = fit_input(os.path.join(scan_dir, f"{name}.xyz"))
        t0 = time.perf_counter()
        on = denoise(data, **kw, creases=True)
        t1 = time.perf_counter()
        off = denoise(data, **kw, creases=False)
        same = np.array_equal(on.z_smooth, off.z_smooth, equal_nan=True)
        changed += (not same) and name in SCANS
        diff = np.nanmax(np.abs(on.z_smooth - off.z_smooth)) / np.ptp(data[:, 2])
        print(f"{name:32s} points {len(data):6d}  features {int(on.crease_points.sum()):5d}  "
              f"identical {same!s:5s}  max |diff| / z-range {diff:.1e}  "
              f"({t1 - t0:.1f} s on, {time.perf_counter() - t1:.1f} s off)", flush=True)
    return 1 if changed else 0          # a shared scan's surface changed


if __name__ == "__main__":
    raise SystemExit(main())
