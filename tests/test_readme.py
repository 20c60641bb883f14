"""The README's Python example runs as written (in a temporary directory)."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_example_runs(tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(# README example.*?)```", README.read_text(), re.S)
    assert len(blocks) == 1
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(blocks[0], str(README), "exec"), ns)
    fit, lib, leaf = ns["fit"], ns["lib"], ns["leaf"]
    assert type(fit.frame).__name__ == "MidribFrame" and ns["z"].shape == (3,)
    assert lib.species() == ["sugar beet"] and len(lib["sugar beet"]) == 1
    assert leaf.area > 0 and (tmp_path / "leaf.usdc").stat().st_size > 1000
    from leafsurf.export.usd import read_usd_meshes

    (_, tris), = read_usd_meshes(tmp_path / "leaf.usdc")
    assert len(tris) == len(leaf.faces)
