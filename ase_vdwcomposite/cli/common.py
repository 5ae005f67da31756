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


def cutoff(text):
    """``4000`` → 4000.0 (Å), or ``auto``."""
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"cutoff {text!r}: expected a distance in Å or "
                                         "'auto'") from None


#: The help of ``--model``.
MODEL_HELP = ("the model: 'auto' (default), the cheapest the model ladder shows as accurate "
              "as the paper's (docs/model.md); 'paper', the paper's own: 800 nm cutoff with "
              "plain truncation as in LAMMPS")


def model_calculator(args):
    """The calculator parameters that ``--model``, ``--cutoff`` and ``--far-field-tol`` ask
    for; ValueError when ``--model paper`` meets a cutoff option."""
    from ..experiments.runs import PAPER_MODEL

    given = {k: v for k, v in (("cutoff", args.cutoff), ("far_field_tol", args.far_field_tol))
             if v is not None}
    if args.model == "paper":
        if given:
            raise ValueError(f"--model paper is the paper's cutoff; leave out "
                             f"--{next(iter(given)).replace('_', '-')}")
        return {k: PAPER_MODEL[k] for k in ("cutoff", "cutoff_mode")}
    return given


def add_model_options(group):
    """--model, --cutoff and --far-field-tol."""
    group.add_argument("--model", choices=("auto", "paper"), default="auto", help=MODEL_HELP)
    group.add_argument("--cutoff", type=cutoff, default=None,
                       help="vdW cutoff, Å, or 'auto' (default): the smallest whose far-field "
                            "force bound at the scene's density is within --far-field-tol")
    group.add_argument("--far-field-tol", type=float, default=None, metavar="F",
                       help="the force error an 'auto' cutoff may leave on one particle, "
                            "eV/Å (1e-7)")
