"""Trajectories to tables: one row per frame, protocol, stress and every measure per model.

Frame conventions (the strain runner writes them): ``atoms.info`` may hold ``time`` (s),
``strain`` (engineering strain along x), ``stretch`` (λ) and any other scalar (e.g. ``gtol``);
the calculator's results may hold ``energy`` (eV) and ``stress`` (ASE Voigt xx yy zz yz xz xy,
eV/Å³).  A value a frame lacks is NaN in its row.

Column names: protocol and frame values by their own names (``frame``, ``time``, ``strain``,
``stretch``, …, ``energy``, ``stress_xx`` …); measures as ``"<model label>:<measure>"``, e.g.
``"threshold_3nm:rhobar"`` (:func:`column_name`); ensemble statistics append ``":mean"`` and
``":sem"``.  Booleans (percolation) are 1.0 / 0.0, NaN for non-periodic axes.

Units: a table knows the unit of each column (:meth:`Table.unit`; frame fields from
:data:`ase_vdwcomposite.frames.FIELDS`, measures from the conduction model's unit); a CSV header
carries it as ``name [unit]`` (``time [s]``, ``threshold_3nm:rhobar [1/Å]``, UTF-8), nothing
for a dimensionless column.  :meth:`Table.read_csv` splits it off again, so column names stay
the bare names in code.
"""
import csv
import math
import re
import warnings
from pathlib import Path

import numpy as np

from ..frames import FIELDS as FRAME_FIELDS, RENAMED as FRAME_RENAMES
from .measures import compute_measures, measure_names, measure_units
from ..geometry import particle_radius
from .network import Contacts, electrical_network
from .tunnelling import as_conduction

#: info keys put first, in this order, when present.
PROTOCOL = ("time", "strain", "stretch")
#: Voigt stress columns, eV/Å³.
STRESS = ("stress_xx", "stress_yy", "stress_zz", "stress_yz", "stress_xz", "stress_xy")
#: info keys that describe the structure, not the frame (left out of tables).
STRUCTURE_INFO = ("radius", "dimension")
#: columns that an ensemble copies from its runs instead of averaging (they must agree).
SHARED = ("frame", "time", "strain", "stretch")
#: info keys and columns that format-1 frames name otherwise (theirs → the name here,
#: :data:`ase_vdwcomposite.frames.RENAMED`): their trajectories and tables read with these names.
RENAMED = FRAME_RENAMES
#: Units of the frame columns (ASE units; "" dimensionless).
FRAME_UNITS = {**{k: unit for k, (unit, _) in FRAME_FIELDS.items()}, "energy": "eV",
               **{k: "eV/Å³" for k in STRESS}}
_HEADER = re.compile(r"^(.*\S) \[([^\[\]]+)\]$")


def model_units(unit):
    """Units of the measures for conductances in ``unit`` (``"1"`` for a count of contacts:
    k̄ dimensionless, σ̄ in Å, ρ̄ in 1/Å)."""
    out = {}
    for measure, u in measure_units(unit).items():
        u = u.replace("1/(1·Å)", "1/Å").replace("1·Å", "Å")
        out[measure] = "" if u == "1" else u
    return out


def column_name(measure, label=None, stat=None):
    """``measure``, ``"label:measure"``, and ``":stat"`` appended for ensemble statistics."""
    name = measure if label is None else f"{label}:{measure}"
    return name if stat is None else f"{name}:{stat}"


class Table:
    """Named columns of equal length (1-D float arrays), in insertion order.

    ``table[name]`` is a column; ``table.names`` the names; ``table.unit(name)`` its unit
    (``""`` dimensionless or unknown); :meth:`write_csv` and :meth:`read_csv` store it as CSV
    (header ``name [unit]``, full float precision; ``nan`` and ``inf`` as words).
    """

    def __init__(self, columns=None, units=None):
        self._cols = {}
        self._units = {}
        units = units or {}
        for name, values in (columns or {}).items():
            self.add(name, values, units.get(name, ""))

    def add(self, name, values, unit=""):
        """Add (or replace) column ``name``; ``unit`` e.g. ``"s"``, ``"eV/Å³"``."""
        values = np.asarray(values, dtype=float).reshape(-1)
        if self._cols and values.size != len(self):
            raise ValueError(f"column {name!r} has {values.size} rows, the table {len(self)}")
        self._cols[str(name)] = values
        if unit:
            self._units[str(name)] = str(unit)
        else:
            self._units.pop(str(name), None)

    def unit(self, name):
        """The unit of column ``name`` (``""`` when dimensionless or unknown)."""
        self[name]
        return self._units.get(name, "")

    def header(self, name):
        """``name [unit]`` as in a CSV header (the bare name for a dimensionless column)."""
        unit = self.unit(name)
        return f"{name} [{unit}]" if unit else name

    @property
    def names(self):
        return list(self._cols)

    def __getitem__(self, name):
        try:
            return self._cols[name]
        except KeyError:
            raise KeyError(f"no column {name!r}; columns: {', '.join(self._cols)}") from None

    def __contains__(self, name):
        return name in self._cols

    def __len__(self):
        return next(iter(self._cols.values())).size if self._cols else 0

    def __repr__(self):
        return f"Table({len(self)} rows: {', '.join(self._cols)})"

    def labels(self):
        """Model labels that have measure columns, in order."""
        known = set(measure_names(3))
        out = []
        for name in self._cols:
            parts = name.split(":")
            if len(parts) >= 2 and parts[1] in known and parts[0] not in out:
                out.append(parts[0])
        return out

    def write_csv(self, path):
        path = Path(path)
        with path.open("w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow([self.header(n) for n in self.names])
            cols = [self._cols[n] for n in self.names]
            for row in zip(*cols):
                writer.writerow([_fmt(x) for x in row])
        return path

    @classmethod
    def read_csv(cls, path):
        with Path(path).open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
        if not rows:
            raise ValueError(f"{path}: empty file, expected a header row")
        header, data = rows[0], rows[1:]
        names, units = [], {}
        for text in header:
            m = _HEADER.match(text)
            name = m.group(1) if m else text
            names.append(name)
            if m:
                units[name] = m.group(2)
        bad = [k for k, r in enumerate(data) if len(r) != len(names)]
        if bad:
            raise ValueError(f"{path}: row {bad[0] + 2} has {len(data[bad[0]])} fields, the "
                             f"header {len(names)}")
        values = np.array([[float(x) for x in r] for r in data]).reshape(len(data), len(names))
        # a table without units is of format-1 frames, whose names are mapped; a file with
        # units has the names here (its ``stress [MPa]`` is the summary's stress, not a rename)
        new = names if units else [RENAMED.get(n, n) if RENAMED.get(n) not in names else n
                                   for n in names]
        units = {b: units[a] for a, b in zip(names, new) if a in units}
        return cls({n: values[:, k] for k, n in enumerate(new)}, units)


def _fmt(x):
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x == int(x) and abs(x) < 2**53:
        return str(int(x))
    return repr(float(x))


def _note(err, text):
    """Add context to an exception without changing its type (shown in tracebacks and by the
    command line)."""
    if hasattr(err, "add_note"):
        err.add_note(text)
    else:  # Python < 3.11
        err.__notes__ = getattr(err, "__notes__", []) + [text]


def conduction_models(conduction=None):
    """Models keyed by label from None (``Threshold(30 Å)``), one model or callable, a
    sequence of them, or a dict {label: model}.  Duplicate labels raise ``ValueError``."""
    if isinstance(conduction, dict):
        return {str(k): as_conduction(v) for k, v in conduction.items()}
    if conduction is None or callable(conduction):
        conduction = [conduction]
    out = {}
    for item in conduction:
        model = as_conduction(item)
        if model.label in out:
            raise ValueError(f"two conduction models share the label {model.label!r} "
                             f"({out[model.label]!r} and {model!r}); pass a dict "
                             "{label: model} to name them")
        out[model.label] = model
    return out


def frame_record(atoms):
    """Scalar values of one frame: its info scalars, ``energy`` (eV) and stress (eV/Å³)."""
    rec = {}
    for key, value in atoms.info.items():
        if key in STRUCTURE_INFO:
            continue
        if isinstance(value, (bool, int, float, np.number, np.bool_)):
            rec[RENAMED.get(str(key), str(key))] = float(value)
    results = getattr(atoms.calc, "results", None) or {}
    if "energy" in results:
        rec["energy"] = float(results["energy"])
    stress = results.get("stress")
    if stress is not None:
        stress = np.asarray(stress, dtype=float)
        if stress.shape == (3, 3):
            stress = stress[[0, 1, 2, 1, 0, 0], [0, 1, 2, 2, 2, 1]]
        for name, value in zip(STRESS, stress.reshape(-1)):
            rec[name] = float(value)
    return rec


def analyze_frames(frames, conduction=None, radius=None):
    """Table of an iterable of ``ase.Atoms`` (see :func:`analyze_trajectory`)."""
    models = conduction_models(conduction)
    reach = max(m.threshold for m in models.values())
    records, rows = [], []
    dim = None
    for k, atoms in enumerate(frames):
        r = particle_radius(atoms, radius)
        try:
            contacts = Contacts.from_atoms(atoms, radius=r, reach=reach)
            row = {label: compute_measures(electrical_network(None, model, contacts=contacts))
                   for label, model in models.items()}
        except ValueError as err:
            _note(err, f"in frame {k}")
            raise
        if dim is None:
            dim = contacts.dim
        elif contacts.dim != dim:
            raise ValueError(f"frame {k} is {contacts.dim}D, the frames before it {dim}D")
        rec = frame_record(atoms)
        rec["frame"] = float(k)
        records.append(rec)
        rows.append(row)
    keys = ["frame", *PROTOCOL]  # always there (NaN when no frame has them)
    for rec in records:
        keys += [x for x in rec if x not in keys and x not in STRESS and x != "energy"]
    keys += ["energy", *STRESS]
    table = Table({key: [rec.get(key, np.nan) for rec in records] for key in keys}, FRAME_UNITS)
    for label, model in models.items():
        units = model_units(getattr(model, "unit", "g"))
        for measure in measure_names(dim or 2):
            table.add(column_name(measure, label), [float(row[label][measure]) for row in rows],
                      units.get(measure, ""))
    return table


def analyze_trajectory(path, conduction=None, radius=None, index=":", csv=None):
    """Analyse every frame of a trajectory.

    Parameters
    ----------
    path : str or Path
        Any file ``ase.io.iread`` reads (``.traj``, extxyz, …); tags are aggregate ids.
    conduction : model, callable, sequence of them, or dict {label: model}, optional
        Conduction models (default ``Threshold(30 Å)``); pairs are searched once per frame for
        all of them.
    radius : float, optional
        Particle radius R, Å (default each frame's ``info['radius']``).
    index : str or int or slice
        Frames to read (``ase.io.iread`` syntax, default all).
    csv : str or Path, optional
        Also write the table there.

    Returns
    -------
    Table
        One row per frame: ``frame``, the protocol (``time`` s, ``strain``, ``stretch``, other
        info scalars), ``energy`` (eV), ``stress_*`` (eV/Å³; NaN without calculator results),
        and for every model the measures of
        :mod:`~ase_vdwcomposite.analysis.measures` as ``"<label>:<measure>"``.
    """
    import ase.io

    from ..frames import check_trajectory

    if str(path).endswith(".traj"):
        check_trajectory(path)  # a truncated or foreign file: an error naming it
    try:
        table = analyze_frames(ase.io.iread(str(path), index=index), conduction, radius)
    except ValueError as err:
        _note(err, f"in {path}")
        raise
    if len(table) == 0:
        raise ValueError(f"{path}: no frames read (index {index!r})")
    if csv is not None:
        table.write_csv(csv)
    return table


def ensemble_table(tables, names=None):
    """Mean and standard error across runs (e.g. seeds), row by row.

    Parameters
    ----------
    tables : sequence of Table
        Runs with the same number of rows and the same ``time`` column (when present).
    names : sequence of str, optional
        Run names for error messages.

    Returns
    -------
    Table
        Shared columns (``frame``, ``time``, ``strain``, ``stretch``) as in the runs; every other
        column common to all runs as ``name:mean`` and ``name:sem``; ``n_runs``.  NaN values
        (missing) are skipped; a mean over values that include +inf (ρ̄ of a run without
        edges) is inf.  The standard error is s/√n, s the sample standard deviation over the n
        runs with a finite value (NaN for n < 2 or an infinite mean).
    """
    tables = list(tables)
    if not tables:
        raise ValueError("ensemble_table needs at least one table")
    names = list(names) if names is not None else [f"run {k}" for k in range(len(tables))]
    n_rows = len(tables[0])
    for name, t in zip(names, tables):
        if len(t) != n_rows:
            raise ValueError(f"{name} has {len(t)} rows, {names[0]} {n_rows}; runs of an "
                             "ensemble must follow one protocol")
        if "time" in t and "time" in tables[0]:
            t0, t1 = tables[0]["time"], t["time"]
            same = (np.isnan(t0) & np.isnan(t1)) | np.isclose(t0, t1, rtol=1e-9, atol=1e-12)
            if not same.all():
                k = int(np.flatnonzero(~same)[0])
                raise ValueError(f"{name} has time {float(t1[k])!r} at row {k}, {names[0]} "
                                 f"{float(t0[k])!r}; runs of an ensemble must follow one protocol")
    common = [n for n in tables[0].names if all(n in t for t in tables)]
    out = Table()
    for name in common:
        if name in SHARED:
            out.add(name, tables[0][name], tables[0].unit(name))
    for name in common:
        if name in SHARED:
            continue
        stack = np.stack([t[name] for t in tables])
        n = np.isfinite(stack).sum(axis=0)
        with warnings.catch_warnings():  # all-NaN rows give NaN, as documented
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(stack, axis=0)
            sd = np.nanstd(np.where(np.isfinite(stack), stack, np.nan), axis=0, ddof=1)
        sem = np.where((n >= 2) & np.isfinite(mean), sd / np.sqrt(np.maximum(n, 1)), np.nan)
        out.add(column_name(name, stat="mean"), mean, tables[0].unit(name))
        out.add(column_name(name, stat="sem"), sem, tables[0].unit(name))
    out.add("n_runs", np.full(n_rows, float(len(tables))))
    return out


def analyze_ensemble(paths, conduction=None, radius=None, index=":", csv=None):
    """Analyse several runs of one protocol and average them.

    Returns ``(ensemble, runs)``: the :func:`ensemble_table` and the per-run tables (in the
    order of ``paths``); ``csv`` writes the ensemble table.
    """
    paths = [Path(p) for p in paths]
    runs = [analyze_trajectory(p, conduction, radius, index) for p in paths]
    ens = ensemble_table(runs, names=[str(p) for p in paths])
    if csv is not None:
        ens.write_csv(csv)
    return ens, runs
