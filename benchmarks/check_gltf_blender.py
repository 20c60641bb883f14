"""A placed leaf's .glb imported into Blender (bpy from PyPI) has its real size in metres and
lies as it does in leafsurf (glTF is Y-up, Blender Z-up like leafsurf: its importer turns the
axes back, so the dimensions along x, y and z must be the PLY's).

Run:  python benchmarks/check_gltf_blender.py [BLENDER_PYTHON]

Writes ``leafsurf place soybean --length 120 -o leaf.glb`` (a 120 mm blade) and the same leaf
as ``.ply`` (mm) in a temporary directory with this Python, then imports the .glb with
Blender's glTF importer in BLENDER_PYTHON (a Python where ``pip install bpy`` worked; default:
this one) and prints the imported object's dimensions along x, y, z, the PLY's extents in mm,
and their ratios (expected 0.001 on each axis: the glb is in metres, and Y-up). Exits 1 if a
ratio is off by more than 1e-4 relative, 2 if no Python with bpy is given or found.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

_IMPORT = """
import json, sys, bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=sys.argv[1])
dims = [list(ob.dimensions) for ob in bpy.context.scene.objects if ob.type == "MESH"]
print(json.dumps(dims))
"""


def main(blender_python: str = sys.executable) -> int:
    import trimesh

    probe = subprocess.run([blender_python, "-c", "import bpy"], capture_output=True)
    if probe.returncode:
        print(f"no bpy in {blender_python}: pip install bpy there, or pass a Python that has "
              "it", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("leaf.glb", "leaf.ply"):
            subprocess.run([sys.executable, "-m", "leafsurf", "place", "soybean", "--length",
                            "120", "-o", name], cwd=tmp, check=True, stdout=subprocess.DEVNULL)
        out = subprocess.run([blender_python, "-c", _IMPORT, os.path.join(tmp, "leaf.glb")],
                             capture_output=True, text=True, check=True)
        dims = json.loads(out.stdout.strip().splitlines()[-1])
        ply_mm = trimesh.load(os.path.join(tmp, "leaf.ply"), force="mesh").extents
    blender_m = max(dims, key=max)
    ratios = [b / p for b, p in zip(blender_m, ply_mm)]
    print("Blender imports the .glb at " + " x ".join(f"{b:.5g}" for b in blender_m)
          + " m (x, y, z); the .ply is " + " x ".join(f"{p:.5g}" for p in ply_mm)
          + " mm; ratios " + ", ".join(f"{r:.6g}" for r in ratios) + " (expected 0.001)")
    return 0 if all(abs(r / 1e-3 - 1) < 1e-4 for r in ratios) else 1


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:2]))
