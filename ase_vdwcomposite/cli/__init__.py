"""The ``vdwcomposite`` command.

One module per sub-command — ``build``, ``view``, ``analyze``, ``strain``, ``paper`` — each with
``register(subparsers)`` and ``run(args)``; they import the package's layers, never this
package.  One error policy, here: an error is one line on stderr naming the sub-command (exit
status 2), and the file when ``ase.io`` failed to read one (a truncated or foreign
trajectory); ``--debug`` shows its traceback instead.
"""
import argparse
import importlib
import os
import sys

#: The sub-commands, in the order ``--help`` lists them (module names in this package).
SUBCOMMANDS = ("build", "view", "analyze", "strain", "paper")


def parser():
    """The argument parser of ``vdwcomposite`` with every sub-command."""
    p = argparse.ArgumentParser(
        prog="vdwcomposite",
        description="Filler networks of carbon-black/elastomer composites in ASE: build "
                    "structures, view them, run strain protocols, analyse the electrical "
                    "network, reproduce the paper's experiments.")
    sub = p.add_subparsers(dest="command", required=True)
    for name in SUBCOMMANDS:
        sp = importlib.import_module(f"{__name__}.{name}").register(sub)
        sp.add_argument("--debug", action="store_true",
                        help="on an error, show its traceback instead of one line")
    return p


def one_line(err):
    """An exception as one line: its message (first line) and its notes."""
    text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    if not isinstance(err, (ValueError, OSError, RuntimeError, KeyError, TypeError)):
        text = f"{type(err).__name__}: {text}"
    return text + "".join(f" ({n})" for n in getattr(err, "__notes__", []))


def file_error(err):
    """``err`` naming the file ``ase.io.read`` (or ``iread``) was reading when it was raised,
    as :func:`~ase_vdwcomposite.frames.unreadable` says it (truncated, not an ASE
    trajectory); ``err`` itself when it came from elsewhere or names the file already."""
    reader = os.path.join("ase", "io", "formats.py")
    path, tb = None, err.__traceback__
    while tb is not None:  # the outermost ase.io read: the file the command asked for
        frame = tb.tb_frame
        if path is None and frame.f_code.co_filename.endswith(reader):
            name = frame.f_locals.get("filename")
            path = name if isinstance(name, (str, os.PathLike)) else None
        tb = tb.tb_next
    if path is None or os.fspath(path) in str(err):
        return err
    from ..frames import unreadable
    named = unreadable(path, err)
    if named is err:
        return err
    if not str(path).endswith(".traj"):
        named = ValueError(f"{path}: ase.io.read cannot read it ({type(err).__name__}: {err})")
    return named


def main(argv=None):
    """Run ``vdwcomposite`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status:
    0 done, 1 some ensemble members failed (the report lists them), 2 an error."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser().parse_args(argv)
    args.argv = argv  # for reports that quote the command that made them
    try:
        status = args.func(args)
    except KeyboardInterrupt:
        print(f"vdwcomposite {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as err:  # noqa: BLE001 - the one error policy of the command
        if args.debug:
            raise
        try:
            named = file_error(err)
        except Exception:  # noqa: BLE001 - naming the file must never hide the error itself
            named = err
        print(f"vdwcomposite {args.command}: error: {one_line(named)}  (--debug: traceback)",
              file=sys.stderr)
        return 2
    return status if isinstance(status, int) else 0
