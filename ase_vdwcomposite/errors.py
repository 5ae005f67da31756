"""Exceptions that name the culprit (atom, pair, parameter or axis), and :func:`plain`, the
text of a value in their messages."""
import numbers

import numpy as np


def plain(x):
    """A value as an error message shows it: numbers plain (``0.0``, never
    ``np.float64(0.0)``), tuples and lists of them likewise, anything else by its repr."""
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, bool):
        return repr(x)
    if isinstance(x, numbers.Integral):
        return str(int(x))
    if isinstance(x, numbers.Real):
        return repr(float(x))
    if isinstance(x, (tuple, list)):
        inner = ", ".join(plain(v) for v in x)
        return f"({inner}{',' if len(x) == 1 else ''})" if isinstance(x, tuple) else f"[{inner}]"
    return repr(x)


class OverlapError(ValueError):
    """Two particles of different aggregates overlap (centre distance ≤ 2R).

    Attributes ``i``, ``j`` (atom indices), ``shift`` (periodic image of j) and ``gap``
    (surface gap r − 2R, Å, ≤ 0).
    """

    def __init__(self, i, j, gap, shift=None):
        self.i, self.j, self.gap, self.shift = int(i), int(j), float(gap), shift
        img = "" if shift is None or not any(shift) else f" (image {tuple(int(s) for s in shift)})"
        super().__init__(f"atoms {self.i} and {self.j}{img} of different aggregates overlap: "
                         f"surface gap {self.gap:.6g} Å (centre distance must exceed 2R)")


class AggregateError(ValueError):
    """The tags do not describe rigid aggregates of touching particles."""


class GeometryError(ValueError):
    """The cell, pbc or positions cannot be used (degenerate cell, NaN positions, ...)."""
