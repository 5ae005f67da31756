"""``--option NAME=VALUE``: a benchmark's settings of the minimiser, as a ``NewtonOptions``.

Each ``NAME`` is a field of :class:`ase_vdwcomposite.rigid.newton.NewtonOptions`; ``VALUE`` is
a number (``1e-6``, ``inf``), ``true``/``false`` or ``none``.  The options are built with
``dataclasses.replace(NewtonOptions(), ...)``, so their checks apply; nothing is changed in
module state.

    python benchmarks/bench_equilibrium.py --only minima --seeds 2 --option landings=0
"""
import ast
import dataclasses

WORDS = {"inf": float("inf"), "-inf": -float("inf"), "none": None, "true": True,
         "false": False}


def _value(text):
    key = text.strip().lower()
    if key in WORDS:
        return WORDS[key]
    try:
        return ast.literal_eval(text.strip())
    except (ValueError, SyntaxError):
        raise ValueError(f"not a number, true/false or none: {text!r}") from None


def parse(pairs):
    """{name: value} of ``NAME=VALUE`` strings, checked against NewtonOptions' fields."""
    from ase_vdwcomposite.rigid.newton import NewtonOptions
    names = {f.name for f in dataclasses.fields(NewtonOptions)}
    out = {}
    for pair in pairs:
        name, eq, value = pair.partition("=")
        name = name.strip()
        if not eq:
            raise SystemExit(f"--option takes NAME=VALUE, got {pair!r}")
        if name not in names:
            raise SystemExit(f"--option {name}: NewtonOptions has no such field; it has "
                             f"{', '.join(sorted(names))}")
        try:
            out[name] = _value(value)
        except ValueError as err:
            raise SystemExit(f"--option {pair}: {err}") from None
    return out


def options(changes=None, **more):
    """NewtonOptions() with ``changes`` (a {name: value} or NAME=VALUE strings) and ``more``."""
    from ase_vdwcomposite.rigid.newton import NewtonOptions
    if changes is not None and not isinstance(changes, dict):
        changes = parse(changes)
    try:
        return dataclasses.replace(NewtonOptions(), **dict(changes or {}, **more))
    except (TypeError, ValueError) as err:
        raise SystemExit(f"NewtonOptions: {err}") from None


def add_argument(parser):
    parser.add_argument("--option", action="append", default=[], metavar="NAME=VALUE",
                        help="a NewtonOptions field for the minimiser (repeatable), e.g. "
                             "landings=0")


def keywords(pairs):
    """``{"options": NewtonOptions(...)}`` for the minimiser's keywords, or {} without
    ``pairs`` (the minimiser's defaults)."""
    return {"options": options(pairs)} if pairs else {}
