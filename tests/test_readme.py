"""The README's Python examples run as written (each in a temporary directory), and do what
the README says they do."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def readme_examples() -> dict[str, str]:
    """``{'a': source, 'b': ..., 'c': ...}``: the README's blocks that start
    ``# README example (X)``."""
    blocks = re.findall(r"```python\n(# README example \((\w)\).*?)```", README.read_text(), re.S)
    return {key: code for code, key in blocks}


def run_example(key: str, tmp_path: Path, monkeypatch) -> dict:
    monkeypatch.chdir(tmp_path)
    ns: dict = {"__name__": f"readme_example_{key}"}
    exec(compile(readme_examples()[key], f"{README}: example ({key})", "exec"), ns)
    return ns


def test_readme_has_the_three_jobs():
    assert sorted(readme_examples()) == ["a", "b", "c"]
    assert len(README.read_text().splitlines()) <= 200


def test_example_a_lpy_model_gets_library_leaves(tmp_path, monkeypatch):
    ns = run_example("a", tmp_path, monkeypatch)
    plant, canopy, leaf = ns["plant"], ns["canopy"], ns["leaf"]
    assert len(plant.leaves) == 8 == len(canopy)          # one leaf per derivation step
    assert leaf.params["length"] > 8.0       # it grew: Leaf(l, b) -> Leaf(1.25 l, ...)
    # the turtle's frame is orthonormal and the first leaf is tilted 55 degrees off the stem
    frame = np.array([leaf.heading, leaf.left, leaf.up])
    np.testing.assert_allclose(frame @ frame.T, np.eye(3), atol=1e-12)
    assert np.degrees(np.arccos(leaf.heading[2])) == pytest.approx(55.0, abs=1e-9)


def test_example_b_canopy_to_usd_and_light(tmp_path, monkeypatch, capsys):
    shutil.copytree(ROOT / "lsystem_examples", tmp_path / "lsystem_examples")
    ns = run_example("b", tmp_path, monkeypatch)
    canopy, light = ns["canopy"], ns["light"]
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(tmp_path / "rows.usdc"))
    instancers = [UsdGeom.PointInstancer(p) for p in stage.Traverse()
                  if p.IsA(UsdGeom.PointInstancer)]
    assert len(instancers) == 1
    assert len(instancers[0].GetProtoIndicesAttr().Get()) == len(canopy) == 48
    assert 0.0 < light.total < 1.0 and len(light.fraction) == len(canopy)
    assert "48 leaves intercept" in capsys.readouterr().out


def test_example_c_library_from_scans(tmp_path, monkeypatch):
    ns = run_example("c", tmp_path, monkeypatch)
    fit, lib, leaf = ns["fit"], ns["lib"], ns["leaf"]
    assert type(fit.frame).__name__ == "MidribFrame" and ns["z"].shape == (3,)
    assert lib.species() == ["sugar beet"] and len(lib["sugar beet"]) == 1
    assert leaf.area > 0 and (tmp_path / "leaf.usdc").stat().st_size > 1000
    from leafsurf.export.usd import read_usd_meshes

    (_, tris), = read_usd_meshes(tmp_path / "leaf.usdc")
    assert len(tris) == len(leaf.faces)


def test_readme_instance_signature_is_the_code_s():
    """The README gives ``template.instance``'s options with their real defaults."""
    import inspect

    from leafsurf.library.instance import instance

    text = re.sub(r"\s+", " ", README.read_text())
    sig = inspect.signature(instance)
    for name in ("width", "bend", "bend_profile", "bending", "twist", "curl", "resolution"):
        assert f"{name}={sig.parameters[name].default!r}" in text, name
