"""A placed leaf's .glb imported into Blender (bpy from PyPI) has its real size in metres.

Run:  python benchmarks/check_gltf_blender.py [BLENDER_PYTHON]

Writes ``leafsurf place soybean --length 120 -o leaf.glb`` (a 120 mm blade) and the same leaf
as ``.ply`` (mm) in a temporary directory with this Python, then imports the .glb with
Blender's glTF importer in BLENDER_PYTHON (a Python where ``pip install bpy`` worked; default:
this one) and prints the imported object's largest dimension, the PLY's in mm, and their
ratio (expected 0.001: the glb is in metres). Exits 1 if the ratio is off by more than 1e-4
relative, 2 if no Python with bpy is given or found.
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
        ply_mm = float(trimesh.load(os.path.join(tmp, "leaf.ply"), force="mesh").extents.max())
    blender_m = max(max(d) for d in dims)
    ratio = blender_m / ply_mm
    print(f"Blender imports the .glb at {blender_m:.5g} m; the .ply is {ply_mm:.5g} mm; "
          f"ratio {ratio:.6g} (expected 0.001)")
    return 0 if abs(ratio / 1e-3 - 1) < 1e-4 else 1


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:2]))
