"""Argument types shared by the sub-commands."""
import argparse


def mixture(text):
    """``25x15,25x5`` → [(25, 15), (25, 5)] (count × particles per aggregate)."""
    out = []
    for part in text.split(","):
        try:
            count, size = part.lower().replace("×", "x").split("x")
            out.append((int(count), int(size)))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"mixture entry {part!r}: expected COUNTxSIZE, e.g. 25x15,25x5") from None
    return out


def lengths(text):
    """``36000,36000`` → [36000.0, 36000.0] (Å)."""
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"cell {text!r}: expected lengths in Å, e.g. "
                                         "36000,36000") from None
