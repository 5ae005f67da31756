"""Argument types shared by the sub-commands."""
import argparse


def mixture(text):
    """``25x15,25x5`` → [(25, 15), (25, 5)] (count × particles per aggregate), as
    :func:`~ase_vdwcomposite.build.composite.parse_mixture` reads it."""
    from ..build.composite import parse_mixture

    try:
        return parse_mixture(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def lengths(text):
    """``36000,36000`` → [36000.0, 36000.0] (Å)."""
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"cell {text!r}: expected lengths in Å, e.g. "
                                         "36000,36000") from None
