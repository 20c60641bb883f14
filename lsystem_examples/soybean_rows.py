"""The plants of ``soybean_rows.lpy``, written as a plain-Python leafsurf L-system.

Six soybean shoots (those of ``soybean_shoot.py``), 150 mm apart in two rows 450 mm apart,
each turned by its own angle about the vertical, placed by the L-system itself. Units: mm.

Run it without L-Py:  leafsurf canopy lsystem_examples/soybean_rows.py --age 10 -o rows.usdc
"""

from leafsurf.lsystem import LSystem

SPECIES = "soybean"
UNITS = "mm"
LEAF = ("length", "bend")
SPACING = 150.0
ROW_SPACING = 450.0
#: (x, y) of each plant's base and its turn about the vertical (degrees)
PLANTS = ((0, 0, 12), (SPACING, 0, 161), (2 * SPACING, 0, 277),
          (0, ROW_SPACING, 64), (SPACING, ROW_SPACING, 203), (2 * SPACING, ROW_SPACING, 331))


def lsystem(age: int = 10) -> LSystem:
    axiom = []
    for x, y, turn in PLANTS:
        axiom += ["[", ("@M", x, y, 0), ("/", turn), ("_", 2), ("A", 0), "]"]
    ls = LSystem(axiom, derivation_length=age, names={"A", "Leaf"})

    @ls.production("A")
    def apex(n):
        return [("F", 18), "[", ("&", 55), ("Leaf", 8.0, 10), "]", ("/", 137.5), ("A", n + 1)]

    @ls.production("Leaf")
    def leaf(l, b):
        return [("Leaf", min(l * 1.25, 60.0), min(b + 5, 70))]

    return ls
