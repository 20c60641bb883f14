"""The plant of ``sugarbeet_rosette.lpy``, written as a plain-Python leafsurf L-system.

A sugar beet rosette: a very short stem on the root's crown, which stands 40 mm above the
soil, whose leaves come on a 137.5 degree spiral; young leaves stand up, older ones spread
out, grow long and droop (at most 70 degrees: they arch over the soil, they do not dig into
it). Units: mm.

Run it without L-Py:  leafsurf canopy lsystem_examples/sugarbeet_rosette.py --age 14 -o rosette.usdc
"""

from leafsurf.lsystem import LSystem

SPECIES = "sugar beet"
UNITS = "mm"
LEAF = ("length", "bend")


def lsystem(age: int = 14) -> LSystem:
    ls = LSystem([("_", 4), ("F", 40), ("R", 0)], derivation_length=age, names={"R", "Leaf"})

    @ls.production("R")
    def rosette(n):
        return [("/", 137.5), "[", ("&", 25), ("Leaf", 20.0, 0), "]", ("F", 0.6), ("R", n + 1)]

    @ls.production("Leaf")
    def leaf(l, b):
        return [("Leaf", min(l * 1.18, 180.0), min(b + 6, 70))]

    return ls
