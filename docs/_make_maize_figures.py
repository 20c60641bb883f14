"""Regenerate the maize pictures in docs/ from the bundled maize templates (leaf1 and leaf2)
and print the maize canopy's light interception quoted in the README, with the commands.

Run from the checkout's root:  python docs/_make_maize_figures.py   (about 2 minutes on 2 cores)

Each step is the ``leafsurf`` command printed before it; the meshes, the USD canopy and the
light CSV go to a temporary folder, the pictures to docs/.
"""

from __future__ import annotations

import csv
import os
import shlex
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

#: the canopy of README's maize paragraph: 6 plants in 2 rows, age 10
CANOPY = ("lsystem_examples/maize.py --plants 6 --rows 2 --spacing 0.5 --row-spacing 0.75 "
          "--age 10 --seed 0")
SUN = "60,180"
RAYS = 200_000


def run(command: str) -> None:
    """Run ``leafsurf COMMAND`` in this process (from the checkout's root), printing it."""
    from leafsurf.cli import main

    print(f"$ leafsurf {command}", flush=True)
    code = main(shlex.split(command))
    if code not in (None, 0):
        sys.exit(f"failed ({code}): leafsurf {command}")


def main() -> None:
    os.chdir(ROOT)
    with tempfile.TemporaryDirectory() as tmp:
        leaf = os.path.join(tmp, "leaf.obj")
        run(f"place maize --length 600 --bend 60 -o {leaf} --png docs/maize_leaf.png")
        run(f"place maize --length 600 --bend 60 --template mean -o {leaf} "
            f"--png docs/maize_leaf_mean.png")
        # an adult blade's proportions (width 0.09 of the length, lsystem_examples/maize.py's
        # ASPECT: the templates are a seedling's, 0.43 and 0.30), straightened, bent, twisted
        run(f"place maize --length 600 --width 54 --bending remove --bend 60 --twist 45 "
            f"-o {leaf} --png docs/maize_leaf_twist.png")
        usd = os.path.join(tmp, "maize.usdc")
        run(f"canopy {CANOPY} -o {usd} --png docs/maize_canopy.png")
        light = os.path.join(tmp, "light.csv")
        run(f"light {usd} --sun {SUN} --rays {RAYS} --seed 0 -o {light}")
        with open(light, newline="") as fh:
            rows = list(csv.DictReader(fh))
        print(f"{len(rows)} rows in {os.path.basename(light)}; columns {list(rows[0])}")


if __name__ == "__main__":
    main()
