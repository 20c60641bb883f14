"""The plant of ``soybean_shoot.lpy``, written as a plain-Python leafsurf L-system.

A soybean shoot: internodes with a 137.5 degree spiral phyllotaxis; each leaf starts short
and level and, as it ages, grows in length and droops more. Units: mm.

Run it without L-Py:  leafsurf canopy lsystem_examples/soybean_shoot.py --plants 1 --age 12 -o shoot.usdc
"""

from leafsurf.lsystem import LSystem

SPECIES = "soybean"
UNITS = "mm"
LEAF = ("length", "bend")


def lsystem(age: int = 12) -> LSystem:
    ls = LSystem([("_", 2), ("A", 0)], derivation_length=age, names={"A", "Leaf"})

    @ls.production("A")
    def apex(n):
        return [("F", 18), "[", ("&", 55), ("Leaf", 8.0, 10), "]", ("/", 137.5), ("A", n + 1)]

    @ls.production("Leaf")
    def leaf(l, b):
        return [("Leaf", min(l * 1.25, 60.0), min(b + 5, 70))]

    return ls
