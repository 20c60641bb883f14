"""The plant of ``maize.lpy``, written as a plain-Python leafsurf L-system.

A maize plant: distichous leaves (each phytomer turned by 180 degrees from the one below),
internodes, blade lengths and insertion angles by rank (lower leaves short and spread out,
the middle ones longest, upper ones more erect), each blade arching over more as it ages.
Units: mm.

Run it without L-Py:  leafsurf canopy lsystem_examples/maize.py --plants 1 --age 10 -o maize.usdc
"""

from leafsurf.lsystem import LSystem

SPECIES = "maize"
UNITS = "mm"
#: blade width over length: an adult maize blade (the library's are seedling leaves)
ASPECT = 0.09
LEAF = ("length", "bend")


def blade_length(rank: int) -> float:
    """Blade length (mm) of the leaf of ``rank`` (1 = lowest): longest at rank 10."""
    return 120 + 80 * rank - 4 * rank * rank


def insertion_angle(rank: int) -> float:
    """Angle (degrees) between the stem and a new blade of ``rank``: upper leaves more erect."""
    return 62 - 3 * rank


def lsystem(age: int = 10) -> LSystem:
    ls = LSystem([("_", 10), ("A", 1)], derivation_length=age, names={"A", "Leaf"})

    @ls.production("A")
    def apex(n):
        return [("F", 10 + 14 * n), "[", ("&", insertion_angle(n)),
                ("Leaf", blade_length(n), 25), "]", ("/", 180), ("A", n + 1)]

    @ls.production("Leaf")
    def leaf(l, b):
        return [("Leaf", l, min(b + 12, 100))]

    return ls
