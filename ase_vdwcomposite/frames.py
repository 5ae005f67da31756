"""Strain-run frames, defined in one place: what a time step writes, and how to read it back.

A frame is a plain :class:`ase.Atoms` — positions (Å), cell, pbc, tags (aggregate ids), masses,
the structure record in ``info`` (``radius`` Å, ``dimension``, ``fraction``, ``seed``, ``units``,
``builder``), the step's scalars :data:`FIELDS` in ``info``, and a
``SinglePointCalculator`` with ``energy`` / ``free_energy`` (vdW + the bonds' incremental
potential, eV), ``forces`` and ``stress`` (the virial stress, Voigt, eV/Å³; 2D: V = area ×
|a₃|).  ``forces`` (eV/Å) are the residual forces: the particle forces projected onto the
aggregates' rigid-body modes (:func:`residual_forces`), ~0 at a minimum, so the ``fmax`` of
``ase db`` and ``ase gui`` judges convergence.  The particle forces before that projection
(N × 3, eV/Å) are ``info['particle_forces']`` (:data:`PARTICLE_FORCES`; in a ``.traj``
stored binary beside the atoms, where the readers here find them and ``ase.io.read`` does
not).  No ``info`` key collides with a calculator property, so ``ase.io`` writes a frame to
``.traj``, extxyz or an ``ase db`` and reads it back unchanged, with only ASE installed.

The step's state — the bond state (:class:`~ase_vdwcomposite.BondState`, arrays) and the run's
settings — is what the next step needs besides the atoms.  In memory it sits in ``info`` under
:data:`STATE_KEYS` (``bonds``, ``strain_run``, plain dicts).  :func:`write` stores it in the
``.traj`` frame as binary arrays beside the atoms (a ``strain`` entry that ``ase.io.read``,
``ase gui`` and ``ase db`` skip); :func:`read_frame` with ``state=True`` puts it back.  Files
of format 1 hold it as JSON in ``info``; they read the same.

Every frame a reader here gives (:func:`read_frames`, :func:`read_frame`,
:func:`read_traj_frame`, or ``ase.io.read``) goes to every writer: :func:`write` (``.traj``,
with the state), :func:`to_db` (with the state as row data) and :func:`write_extxyz` (without
the state, which is no scalar).  A file that is not an ASE trajectory, or is truncated, raises
``ValueError`` naming the file (:func:`check_trajectory`).
"""
import json
import warnings
from pathlib import Path

import numpy as np
from ase import Atoms
from ase.calculators.calculator import all_properties
from ase.calculators.singlepoint import SinglePointCalculator
from ase.io import Trajectory, read

from .rigid.constraint import RigidAggregates

#: The scalars of a step in ``info``: name → (unit, meaning).
FIELDS = {
    "step": ("", "k, 0 = the start"),
    "time": ("s", "t_k = k Δt"),
    "strain": ("", "protocol strain s_k (engineering strain along x; γ for shear)"),
    "stretch": ("", "1 + s_k (λ)"),
    "deformation_gradient": ("", "F(s_k), 3 × 3"),
    "energy_vdw": ("eV", "van der Waals energy"),
    "energy_bonds": ("eV", "the bonds' incremental potential of the step (minimised)"),
    "elastic_energy": ("eV", "the paper's Σ ½ σ ε r₀ a_b"),
    "bond_stress_sum": ("eV/Å³", "total viscoelastic bond stress Σ_b |σ_b| (the paper's "
                                 "measure; not the virial stress, which is the calculator's)"),
    "nbonds": ("", "number of bonds"),
    "gtol": ("eV/Å", "minimiser tolerance of the step"),
    "nit": ("", "minimiser iterations (with the relaxations of a split deformation)"),
    "nfev": ("", "energy evaluations"),
    "gradient_norm": ("eV/Å", "‖g‖₂ at the end of the step"),
    "converged": ("", "the step ended at a verified minimum"),
    "minimise_status": ("", "the minimiser's status"),
    "minimise_time": ("s", "wall time of the step's minimisation"),
    "separation_pairs": ("", "pairs the deformation pushed apart after its move"),
    "separation_shift": ("Å", "the largest translation of an aggregate by those pushes"),
    "deform_increments": ("", "affine increments of the deformation (1; more when jammed "
                              "contacts split the step; 0 on a hold)"),
    "necks_yielded": ("", "aggregate necks that yielded in the step (each split an aggregate "
                          "in two: the tags hold the pieces)"),
}
#: The step's state, kept in ``info`` in memory and stored binary in a ``.traj``.
STATE_KEYS = ("bonds", "strain_run")
#: Frame fields that format 1 names otherwise: its name → the name here.
RENAMED = {"stress": "bond_stress_sum"}
#: ``info`` key of the particle forces before the rigid projection (N × 3, eV/Å).
PARTICLE_FORCES = "particle_forces"


def _bare(atoms):
    """numbers, positions, cell, pbc, tags and masses of ``atoms``, nothing else."""
    out = Atoms(numbers=atoms.numbers, positions=atoms.positions.copy(),
                cell=atoms.cell.array.copy(), pbc=atoms.pbc.copy(), tags=atoms.get_tags())
    if atoms.has("masses"):
        out.set_masses(atoms.get_masses())
    return out


def frame(atoms, info, results):
    """A constraint-free frame of ``atoms`` (positions, cell, pbc, tags, masses, structure
    ``info``) with the step's ``info`` added and calculator ``results``."""
    out = _bare(atoms)
    out.info.update({k: v for k, v in atoms.info.items() if k not in info})
    # the calculator's copy of the atoms before the step's info is added (ASE compares no info;
    # the copy would deep-copy the bond state)
    out.calc = SinglePointCalculator(out, **results)
    out.info.update(info)
    return out


def residual_forces(atoms, forces):
    """``forces`` (N × 3, eV/Å) as the constraints of ``atoms`` leave them (a copy): with
    :class:`~ase_vdwcomposite.RigidAggregates`, projected onto the rigid-body modes — the
    residual a minimiser drives to 0."""
    out = np.array(forces, dtype=float)
    for constraint in atoms.constraints:
        constraint.adjust_forces(atoms, out)
    return out


def structure(frame_atoms, rigid=True):
    """The atoms of a frame without the step: positions, cell, pbc, tags, masses, structure
    ``info``, and (``rigid``) a fresh :class:`~ase_vdwcomposite.RigidAggregates` — the same
    whether the frame is in memory or read back."""
    atoms = _bare(frame_atoms)
    skip = set(FIELDS) | set(STATE_KEYS) | set(RENAMED) | {PARTICLE_FORCES}
    atoms.info.update({k: v for k, v in frame_atoms.info.items() if k not in skip})
    if rigid:
        RigidAggregates.attach(atoms)
    return atoms


# --- .traj files -------------------------------------------------------------------------------
def write(traj, atoms):
    """Append the frame ``atoms`` to the open :class:`ase.io.Trajectory` ``traj``: its state
    (:data:`STATE_KEYS` in ``info``) and particle forces (:data:`PARTICLE_FORCES`) as binary
    arrays beside the atoms, the rest as ASE writes it."""
    aside = [k for k in (*STATE_KEYS, PARTICLE_FORCES) if k in atoms.info]
    info = atoms.info
    try:
        if aside:
            # the frame without them, written as it is (a copy would deep-copy the state)
            atoms.info = {k: v for k, v in info.items() if k not in aside}
            child = traj.backend.child("strain")
            if "bonds" in info:
                _write_dict(child.child("bonds"), info["bonds"])
            if "strain_run" in info:
                _write_dict(child.child("run"), info["strain_run"])
            if PARTICLE_FORCES in info:  # ASE would write them as JSON: 2 ms per 500 particles
                child.write(PARTICLE_FORCES, np.asarray(info[PARTICLE_FORCES], dtype=float))
        # the results handed over: ASE would otherwise compare the atoms with the calculator's
        # (np.allclose over every array) once per stored property, 1 ms of a 20 ms strain step
        results = dict(atoms.calc.results) if isinstance(atoms.calc, SinglePointCalculator) \
            else {}
        traj.write(atoms, **results)
    finally:
        atoms.info = info  # the caller's frame keeps its state, whatever happened


def _write_dict(writer, d):
    """Arrays of ``d`` binary, nested dicts and scalars as they are."""
    for key, value in d.items():
        if isinstance(value, np.ndarray) and value.ndim:
            writer.write(key, value)
        elif isinstance(value, dict):
            writer.write(key, {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                               for k, v in value.items()})
        else:
            writer.write(key, value)


def _read_dict(reader):
    out = {}
    for key in reader.keys():
        value = reader.get(key)
        out[key] = np.asarray(value) if hasattr(value, "read") else value
    return out


def state_of(traj, index):
    """The state dicts (:data:`STATE_KEYS`) of frame ``index`` of an open trajectory, {} when it
    has none (a frame that is not from a strain run, or format 1: then in ``info``)."""
    item = traj.backend[index]
    if "strain" not in item:
        return {}
    entry = item.strain
    out = {}
    if "bonds" in entry:
        out["bonds"] = _read_dict(entry.bonds)
    if "run" in entry:
        out["strain_run"] = _read_dict(entry.run)
    return out


def _upgrade(atoms):
    for old, new in RENAMED.items():
        if old in atoms.info and new not in atoms.info and "strain_run" in atoms.info:
            atoms.info[new] = atoms.info.pop(old)
    return atoms


def read_traj_frame(traj, index=-1, state=True):
    """Frame ``index`` of an open strain-run :class:`ase.io.Trajectory`, with its particle
    forces and (``state=True``) its state in ``info``."""
    atoms = _upgrade(traj[index])
    item = traj.backend[index]
    if "strain" in item and PARTICLE_FORCES in item.strain:
        atoms.info[PARTICLE_FORCES] = np.asarray(item.strain.get(PARTICLE_FORCES))
    if state:
        atoms.info.update(state_of(traj, index))
    else:
        for k in STATE_KEYS:
            atoms.info.pop(k, None)
    return atoms


# --- files that cannot be read ---------------------------------------------------------------
#: Errors of a file that is not there (or not to be read), passed on as they are.
_NO_FILE = (FileNotFoundError, PermissionError, IsADirectoryError)
#: The first bytes of an ASE trajectory (a ULM file with the ``ASE-Trajectory`` tag).
ULM_MAGIC, TRAJECTORY_TAG = b"- of Ulm", b"ASE-Trajectory"


def _foreign(path):
    """Why ``path`` is not an ASE trajectory (its first bytes are no ULM header with the
    trajectory tag, nor the start of one), or None."""
    with open(path, "rb") as fd:
        head = fd.read(len(ULM_MAGIC) + 16)  # the magic and the tag, padded to 16 bytes
    if len(head) < len(ULM_MAGIC) + 16 and (ULM_MAGIC + TRAJECTORY_TAG).startswith(head.rstrip()):
        return None  # the start of a header
    if head[:len(ULM_MAGIC)] != ULM_MAGIC:
        return "no ULM header"
    tag = head[len(ULM_MAGIC):].rstrip()
    if tag != TRAJECTORY_TAG:
        return f"a ULM file tagged {tag.decode('ascii', 'replace')!r}"
    return None


def unreadable(path, err, frame=None):
    """The ``ValueError`` for the file ``path`` that failed to read with ``err``: it names the
    file and says whether it is not an ASE trajectory or a truncated one (``frame``: the frame
    that failed)."""
    path = Path(path)
    try:
        size = path.stat().st_size
        foreign = _foreign(path)
    except OSError:
        return err
    if foreign is not None:
        return ValueError(f"{path}: not an ASE trajectory ({foreign}; {size} bytes)")
    if size < len(ULM_MAGIC) + 16:
        return ValueError(f"{path}: truncated ASE trajectory ({size} bytes, not even a whole "
                          "header)")
    at = "" if frame is None else f" at frame {frame}"
    return ValueError(f"{path}: truncated (or damaged) ASE trajectory: reading failed{at} "
                      f"({size} bytes; {type(err).__name__}: {err})")


def open_trajectory(path):
    """``ase.io.Trajectory(path)`` for reading; :func:`unreadable`'s error when ``path`` is
    not an ASE trajectory or its header is truncated."""
    try:
        return Trajectory(str(path))
    except _NO_FILE:
        raise
    except Exception as err:
        raise unreadable(path, err) from err


def check_trajectory(path):
    """Number of frames of the ASE trajectory ``path`` after reading its header and its last
    frame completely; :func:`unreadable`'s error when it is not an ASE trajectory or
    truncated."""
    with open_trajectory(path) as traj:
        n = len(traj)
        if n:
            try:
                atoms = traj[n - 1]
                _touch(atoms.info)
                if atoms.calc is not None:
                    _touch(atoms.calc.results)
            except Exception as err:
                raise unreadable(path, err, n - 1) from err
    return n


# --- any file ------------------------------------------------------------------------------------
def read_frames(path, index=":", rigid=True, state=False):
    """Frames of a file that ``ase.io.read`` reads (``.traj``, extxyz, an ``ase db``, …) as a
    list, each with :class:`~ase_vdwcomposite.RigidAggregates` attached unless ``rigid=False``.
    ``index`` is an ``ase.io.read`` index (string, int or slice).  From an ``ase db``, the
    rows' key-value pairs and data become ``info`` (as :func:`to_db` wrote them).  From a
    ``.traj`` or an ``ase db``, ``state=True`` adds each frame's bond state and run settings
    to ``info``.  Format-1 frames read with the field names here (``bond_stress_sum``)."""
    path = Path(path)
    if path.suffix == ".traj" or _is_trajectory(path):
        with open_trajectory(path) as traj:
            ids = range(len(traj))[_slice(index)]
            ids = [ids] if isinstance(ids, int) else list(ids)
            frames = []
            for k in ids:
                try:
                    frames.append(read_traj_frame(traj, k, state))
                except Exception as err:
                    raise unreadable(path, err, k) from err
    elif path.suffix == ".db":
        frames = _read_db(path, index, state)
    else:
        try:
            frames = read(str(path), index=index)
        except _NO_FILE:
            raise
        except Exception as err:
            raise ValueError(f"{path}: ase.io.read cannot read it ({type(err).__name__}: "
                             f"{err})") from err
        frames = [frames] if isinstance(frames, Atoms) else list(frames)
        frames = [_upgrade(f) for f in frames]
    if rigid:
        for atoms in frames:
            RigidAggregates.attach(atoms)
    return frames


def read_frame(path, index=-1, rigid=True, state=False):
    """One frame (default the last) of :func:`read_frames`.  A step of a strain run continues
    from ``read_frame(path, k, rigid=False, state=True)``: the frame with its bond state and
    run settings in ``info`` — the input of
    :func:`~ase_vdwcomposite.protocols.runner.step_frame`."""
    return read_frames(path, int(index), rigid, state)[0]


def _is_trajectory(path):
    """Whether the file ``path`` starts with the header of an ASE trajectory (whatever its
    name)."""
    try:
        with open(path, "rb") as fd:
            return fd.read(len(ULM_MAGIC) + len(TRAJECTORY_TAG)) == ULM_MAGIC + TRAJECTORY_TAG
    except OSError:
        return False


def _slice(index):
    if isinstance(index, (int, np.integer, slice)):
        return index
    from ase.io.formats import string2index
    return string2index(index)


#: ``ase db`` names a frame's key-value pairs may not take.
def _db_reserved():
    from ase.db.core import reserved_keys
    return set(reserved_keys)


def to_db(db, atoms, **key_value_pairs):
    """Write the frame ``atoms`` to the open ``ase db`` ``db`` (``ase.db.connect``): scalar
    ``info`` as key-value pairs, the rest (arrays, dicts, strings ASE does not take as keys) as
    row data; returns the row id.  :class:`~ase_vdwcomposite.RigidAggregates` is left out (it
    is rebuilt on reading); :func:`read_frames` puts ``info`` back."""
    reserved = _db_reserved()
    kvp, data = {}, {}
    for key, value in atoms.info.items():
        if isinstance(value, (np.bool_, np.integer, np.floating)):
            value = value.item()
        if (isinstance(value, (bool, int, float, str)) and key not in reserved
                and key.isidentifier() and not (isinstance(value, float)
                                                 and not np.isfinite(value))):
            kvp[key] = value
        else:
            data[key] = json.dumps(value, default=_plain) if isinstance(value, dict) else value
    kvp.update(key_value_pairs)
    plain = _unconstrained(atoms)
    plain.info = {}
    plain.calc = atoms.calc
    return db.write(plain, key_value_pairs=kvp, data={"info": data})


def _unconstrained(atoms):
    """A copy of ``atoms`` without :class:`~ase_vdwcomposite.RigidAggregates` (other
    constraints kept)."""
    out = atoms.copy()
    out.set_constraint([c for c in out.constraints if not isinstance(c, RigidAggregates)])
    return out


def write_extxyz(path, images):
    """Write the frames ``images`` (one ``Atoms`` or a sequence) to the extxyz file ``path``:
    atoms, the step's scalars, the particle forces and the calculator results; not the
    state (:data:`STATE_KEYS`, kept by :func:`write` and :func:`to_db`) nor
    :class:`~ase_vdwcomposite.RigidAggregates` (:func:`read_frames` rebuilds it)."""
    from ase.io import write as ase_write

    images = [images] if isinstance(images, Atoms) else list(images)
    out = []
    for atoms in images:
        plain = _unconstrained(atoms)
        plain.info = {k: v for k, v in atoms.info.items() if k not in STATE_KEYS}
        results = getattr(atoms.calc, "results", {})
        plain.calc = SinglePointCalculator(
            plain, **{k: v for k, v in results.items() if k in all_properties}) \
            if results else None
        out.append(plain)
    ase_write(str(path), out, format="extxyz")


def _plain(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"cannot store {type(x).__name__} in an ase db row")


def _read_db(path, index, state):
    from ase.db import connect
    db = connect(str(path))
    rows = list(db.select(sort="id"))
    picked = rows[_slice(index)]
    picked = [picked] if not isinstance(picked, list) else picked
    out = []
    for row in picked:
        atoms = row.toatoms()
        info = dict(row.key_value_pairs)
        for key, value in row.data.get("info", {}).items():
            if isinstance(value, str) and value[:1] == "{":
                value = json.loads(value)
            if state or key not in STATE_KEYS:
                info[key] = value
        atoms.info.update(info)
        out.append(atoms)
    return out


# --- strain-run files: what reads completely, one frame with its state ----------------------
def readable_frames(path, repair=True):
    """Number of frames of ``path`` that read completely.  With ``repair``, trailing frames
    that do not (a truncated file) are dropped from the file with a warning (the file is
    rewritten through a temporary copy).  0 for a missing or empty file."""
    path = Path(path)
    if not path.is_file() or path.stat().st_size == 0:
        return 0
    if path.stat().st_size < 48:  # killed while the header was written: no frame yet
        if _foreign(path) is not None:
            raise unreadable(path, None)
        warnings.warn(f"{path}: {path.stat().st_size} bytes, an incomplete header; no frames",
                      RuntimeWarning, stacklevel=2)
        return 0
    with open_trajectory(path) as traj:  # a header that is gone: nothing to resume from
        n = len(traj)
        good = n
        while good > 0:
            try:
                a = read_traj_frame(traj, good - 1)
                _touch(a.info)  # every array of the frame (and of its state) read from the file
                if a.calc is not None:
                    _touch(a.calc.results)
                break
            except Exception:
                good -= 1
        if good and "strain_run" not in a.info:
            raise ValueError(f"{path} is not a strain-run trajectory (its frames have no "
                             "'strain_run' info)")
    if good < n:
        warnings.warn(f"{path}: dropped {n - good} unreadable (truncated) frame(s) at the end; "
                      f"{good} frames kept", RuntimeWarning, stacklevel=2)
        if repair:
            _rewrite(path, good)
    return good


def _touch(d):
    """Read every value of a (nested) dict of frame data from the file."""
    for v in d.values():
        if isinstance(v, dict):
            _touch(v)
        else:
            np.asarray(v).tobytes()


def _rewrite(path, n):
    tmp = path.with_name(path.name + ".repair")
    with Trajectory(str(path)) as src, Trajectory(str(tmp), "w") as dst:
        for k in range(n):
            write(dst, read_traj_frame(src, k))
    tmp.replace(path)
