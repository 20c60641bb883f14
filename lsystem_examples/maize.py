"""The plant of ``maize.lpy``, written as a plain-Python leafsurf L-system.

A maize plant: distichous leaves (each phytomer turned by 180 degrees from the one below),
internodes, blade lengths and insertion angles by rank (lower leaves short and spread out,
the middle ones longest, upper ones more erect), each blade arching over more as it ages,
up to 100 degrees for blades of 400 mm and longer, less for shorter ones (a long blade droops
more under its own weight; the short lowest blades stay above the soil). After its 20th leaf
the apex turns into the tassel: an older plant has its 20 leaves.
Units: mm.

Run it without L-Py:  leafsurf canopy lsystem_examples/maize.py --plants 1 --age 10 -o maize.usdc
"""

from leafsurf.lsystem import LSystem

SPECIES = "maize"
UNITS = "mm"
#: blade width over length: an adult maize blade (the library's are seedling leaves)
ASPECT = 0.09
LAST_RANK = 20       # the apex makes 20 leaves, then the tassel: the plant stops growing
LEAF = ("length", "bend")


def blade_length(rank: int) -> float:
    """Blade length (mm) of the leaf of ``rank`` (1 = lowest): longest at rank 10."""
    return 120 + 80 * rank - 4 * rank * rank


def insertion_angle(rank: int) -> float:
    """Angle (degrees) between the stem and a new blade of ``rank``: upper leaves more erect."""
    return 62 - 3 * rank


def max_bend(length: float) -> float:
    """Largest arch (degrees) of a blade of ``length`` mm: 100 from 400 mm on, less below."""
    return 100 * min(1.0, length / 400.0)


def lsystem(age: int = 10) -> LSystem:
    ls = LSystem([("_", 10), ("A", 1)], derivation_length=age, names={"A", "Leaf"})

    @ls.production("A")
    def apex(n):
        if n > LAST_RANK:
            return None                       # the tassel: the apex stays as it is
        return [("F", 10 + 14 * n), "[", ("&", insertion_angle(n)),
                ("Leaf", blade_length(n), 25), "]", ("/", 180), ("A", n + 1)]

    @ls.production("Leaf")
    def leaf(l, b):
        return [("Leaf", l, min(b + 12, max_bend(l)))]

    return ls
