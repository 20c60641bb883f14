"""The ray engine that ``engine='auto'`` picks: Embree when embreex is installed, else the
z-buffer, with the same interception; ``engine='embree'`` without embreex is a clear
MissingDependencyError. The case without embreex runs in a subprocess that blocks the import
(``sys.modules['embreex'] = None``), so it is tested whether or not embreex is installed."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import trimesh

from leafsurf.canopy.light import intercept

REPO = Path(__file__).resolve().parents[1]
HAVE_EMBREE = importlib.util.find_spec("embreex") is not None


def _two_squares() -> list[trimesh.Trimesh]:
    def square(x0, z):
        v = [[x0, 0, z], [x0 + 1, 0, z], [x0 + 1, 1, z], [x0, 1, z]]
        return trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)
    return [square(0.0, 1.0), square(0.5, 0.0)]


_WITHOUT_EMBREEX = textwrap.dedent("""
    import json, sys
    sys.modules["embreex"] = None              # as if embreex were not installed
    import trimesh
    from leafsurf._errors import MissingDependencyError
    from leafsurf.canopy.light import intercept

    def square(x0, z):
        v = [[x0, 0, z], [x0 + 1, 0, z], [x0 + 1, 1, z], [x0, 1, z]]
        return trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)

    r = intercept([square(0.0, 1.0), square(0.5, 0.0)], sun=(60, 270), rays=100_000)
    try:
        intercept(square(0.0, 0.0), sun=(90, 0), rays=1000, engine="embree")
        error = None
    except MissingDependencyError as exc:
        error = str(exc)
    print(json.dumps({"engine": r.engine, "area": r.area.tolist(), "error": error}))
""")


def test_auto_without_embreex_falls_back_to_the_zbuffer():
    res = subprocess.run([sys.executable, "-c", _WITHOUT_EMBREEX], capture_output=True,
                         text=True, env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["engine"] == "zbuffer"
    # the same exact shading as in-process (test_light: the lower square loses the overlap)
    here = intercept(_two_squares(), sun=(60, 270), rays=100_000, engine="zbuffer")
    assert out["area"] == pytest.approx(here.area.tolist(), rel=1e-12)
    assert out["error"] == ("engine='embree' needs embreex: pip install embreex "
                            "(or pip install 'leafsurf[ray]')")


@pytest.mark.skipif(not HAVE_EMBREE, reason="embreex is not installed (pip install embreex)")
def test_auto_with_embreex_uses_embree_and_agrees_with_the_zbuffer():
    auto = intercept(_two_squares(), sun=(60, 270), rays=100_000)
    zbuf = intercept(_two_squares(), sun=(60, 270), rays=100_000, engine="zbuffer")
    assert auto.engine == "embree"
    assert auto.area == pytest.approx(zbuf.area, abs=0.01)


def test_auto_picks_what_is_installed():
    r = intercept(_two_squares(), sun=(90, 0), rays=10_000)
    assert r.engine == ("embree" if HAVE_EMBREE else "zbuffer")
