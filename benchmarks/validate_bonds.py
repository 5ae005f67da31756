"""Validation table of the viscoelastic bonds: measured errors against closed forms and finite
differences (the tests assert bounds; this prints the numbers).

    python benchmarks/validate_bonds.py
"""
import io
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
from ase import Atoms

from ase_vdwcomposite import CompositeCalculator, RigidAggregates, units
from ase_vdwcomposite.build import random_composite
from ase_vdwcomposite.calculators.bonds import (DEFAULT_BOND_AREA, BondState, BondTerm,
                                                advance, create_bonds)
from ase_vdwcomposite.geometry import Scene
from ase_vdwcomposite.testing import numerical_forces, numerical_stress
from ase_vdwcomposite.potentials.prony import Prony
from ase_vdwcomposite.frames import read_frame, readable_frames
from ase_vdwcomposite.protocols import Protocol, run_strain
from ase_vdwcomposite.rigid.system import RigidSystem

PAPER = Prony.paper()
TWO = Prony.from_mpa(1.0, (10.0, 3.0), (1.0, 30.0))
ROWS = []


def row(what, value, bound):
    ROWS.append((what, value, bound))
    print(f"| {what} | {value:.2g} | {bound} |", flush=True)


def run(prony, times, strains):
    h = np.zeros((1, prony.nterms))
    e0, t0, out = 0.0, times[0], []
    for t, e in zip(times, strains):
        h = prony.update(h, np.array([e - e0]), t - t0)
        out.append(prony.stress(np.array([e]), h)[0])
        e0, t0 = e, t
    return np.array(out)


def rel(a, b):
    return float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))


def prony_rows():
    rng = np.random.default_rng(1)
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(1e-3, 3.0, 120))])
    for name, p in (("paper", PAPER), ("two-term", TWO)):
        s = run(p, times, np.full(times.size, 0.5))
        row(f"step strain → ε₀G(t), 121 uneven steps, {name} (max relative)",
            np.max(np.abs(s / (0.5 * p.modulus(times)) - 1)), "1e-12")
    for name, p in (("paper", PAPER), ("two-term", TWO)):
        t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 2.0, 100))])
        s = run(p, t, 0.025 * t)
        ex = p.g_inf * 0.025 * t + sum(g * tau * 0.025 * -np.expm1(-t / tau)
                                       for g, tau in zip(p.g_k, p.tau_k))
        row(f"constant strain rate, 100 uneven steps, {name} (max relative)",
            np.max(np.abs(s[1:] / ex[1:] - 1)), "1e-12")
    kt, ke = [0, 20, 140, 160, 280], [0, 0.5, 0.5, 0, 0]
    t = np.arange(281.0)
    for name, p in (("paper", PAPER), ("two-term", TWO)):
        row(f"paper strain cycle, one bond, {name} (max error / max |σ|)",
            rel(run(p, t, np.interp(t, kt, ke)), p.piecewise_linear_stress(t, kt, ke)), "1e-13")
    errs = []
    for n in (25, 50, 100, 200, 400):
        t = np.linspace(0, 10.0, n + 1)
        exact = TWO.g_inf * 0.5 * np.sin(1.3 * t)
        for g, tau in zip(TWO.g_k, TWO.tau_k):
            wt = 1.3 * tau
            exact = exact + g * 0.5 * wt * (np.cos(1.3 * t) + wt * np.sin(1.3 * t)
                                            - np.exp(-t / tau)) / (1 + wt * wt)
        errs.append(rel(run(TWO, t, 0.5 * np.sin(1.3 * t)), exact))
    order = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    print("| Δt → 0, sinusoid ω = 1.3/s, Δt = 0.4 … 0.025 s: errors "
          + ", ".join(f"{e:.2g}" for e in errs) + f"; observed order {order.min():.3f}–"
          f"{order.max():.3f} | | 2 |")
    row("Δt → 0: error at Δt = 0.025 s", errs[-1], "1e-4")
    for ratio in (1e-300, 1e-12, 1e12, 1e300):
        p = Prony(1.0, (10.0,), (ratio,))
        t = np.arange(281.0)
        s = run(p, t, 0.025 * t)
        ex = 0.025 * t + 10 * ratio * 0.025 * -np.expm1(-t / ratio)
        row(f"τ/Δt = {ratio:g}, 280 steps at constant rate (max relative)",
            np.max(np.abs(s[1:] / ex[1:] - 1)), "1e-12")
    x = 1e-12
    naive = (1 - np.exp(-x)) / x
    row("textbook (1 − e^{−x})/x at x = Δt/τ = 1e-12 (relative error; expm1 form: 0)",
        abs(naive / (-np.expm1(-x) / x) - 1), "—")


def strained(dim, seed):
    atoms = random_composite([4, 4, 3, 3, 2, 1], area_fraction=0.3 if dim == 2 else 0.15,
                             dim=dim, seed=seed, min_gap=30.0)
    st = create_bonds(atoms, horizon=2500.0, prony=TWO)
    rng = np.random.default_rng(seed)
    st = replace(st, eps_b=rng.normal(0, 0.01, st.nbonds),
                 h_bk=rng.normal(0, 0.05, (st.nbonds, 2)) * units.MPa, dt=0.7)
    shift = rng.uniform(-10, 10, (atoms.get_tags().max() + 1, 3))
    if dim == 2:
        shift[:, 2] = 0
    atoms.positions += shift[atoms.get_tags()]
    atoms.calc = CompositeCalculator(bonds=st, cutoff=2500.0)
    return atoms, st


def fd_rows():
    for dim in (2, 3):
        atoms, st = strained(dim, 0)
        term = BondTerm(st)
        out = term.compute(Scene.from_atoms(atoms), forces=True, virial=True, hessian=True)
        h = 1e-3
        fd = np.zeros_like(out["forces"])
        H = out["hessian"].toarray()
        cols = []
        for i in range(len(atoms)):
            for k in range(dim):
                e, f = [], []
                for sign in (1, -1):
                    a = atoms.copy()
                    a.positions[i, k] += sign * h
                    r = term.compute(Scene.from_atoms(a), forces=True)
                    e.append(r["energy"])
                    f.append(Scene.from_atoms(a).embed(r["forces"]).ravel())
                fd[i, k] = -(e[0] - e[1]) / (2 * h)
                cols.append(np.abs(-(f[0] - f[1]) / (2 * h) - H[:, 3 * i + k]).max())
        row(f"bond term forces vs FD of its energy, {dim}D (max error / max |F|)",
            np.abs(fd - out["forces"]).max() / np.abs(out["forces"]).max(), "1e-7")
        row(f"bond term Hessian vs FD of its forces, {dim}D (max error / max |H|)",
            max(cols) / np.abs(H).max(), "1e-7")
        calc = atoms.calc
        f = atoms.get_forces()
        idx = list(range(0, len(atoms), 3))
        nf = numerical_forces(atoms, calc, idx, d=1e-3, dims=dim)
        row(f"calculator (vdW + bonds) forces vs FD, {dim}D",
            np.abs(nf - f[idx]).max() / np.abs(f).max(), "1e-6")
        s = atoms.get_stress()
        comps = [0, 1, 5] if dim == 2 else list(range(6))
        ns = numerical_stress(atoms, calc, d=1e-7, components=comps)
        row(f"calculator (vdW + bonds) stress vs FD, {dim}D",
            np.abs(ns[comps] - s[comps]).max() / np.abs(s).max(), "1e-5")
        RigidAggregates.attach(atoms)
        system = RigidSystem(atoms)
        e0, fr, hess = system.evaluate(hessian=True)
        arms = system.arms()
        g = system.gradient(fr, arms)
        hq = system.hessian(hess, fr, arms)

        def energy(q):
            return system.evaluate(*system.moved(q))[0]

        n = system.ndof
        fdg = np.array([(energy(1e-3 * v) - energy(-1e-3 * v)) / 2e-3 for v in np.eye(n)])
        row(f"rigid-body gradient vs FD, {dim}D", np.abs(fdg - g).max() / np.abs(g).max(),
            "1e-6")
        rng = np.random.default_rng(0)
        worst = 0.0
        for _ in range(4):
            v, w = rng.normal(size=n), rng.normal(size=n)
            hh = 4e-3
            fdh = (energy(hh * (v + w)) - energy(hh * (v - w)) - energy(hh * (w - v))
                   + energy(-hh * (v + w))) / (4 * hh * hh)
            worst = max(worst, abs(fdh - v @ hq @ w) / max(abs(v @ hq @ w), 1e-300))
        row(f"rigid-body Hessian vᵀHw vs FD, {dim}D (relative)", worst, "1e-4")


def bond_rows():
    r0 = 3000.0
    atoms = Atoms("C2", positions=[[0, 0, 0], [r0, 0, 0]], cell=[40000, 40000, 1000],
                  pbc=(True, True, False), tags=[0, 1])
    atoms.info["radius"] = 500.0
    st = create_bonds(atoms, horizon=r0 + 1, prony=TWO)
    calc = CompositeCalculator(cutoff=2500.0)
    atoms.calc = calc
    kt, ke = [0, 20, 140, 160, 280], [0, 0.5, 0.5, 0, 0]
    t = np.arange(1.0, 281.0)
    sig, force = [], []
    for tt, e in zip(t, np.interp(t, kt, ke)):
        st = st.with_step(1.0)
        calc.set_bonds(st)
        atoms.positions[1, 0] = r0 * (1 + e)
        force.append(atoms.get_forces()[1, 0])
        sig.append(calc.get_bond_results()["stress"][0])
        st = advance(st, atoms)
    ex = TWO.piecewise_linear_stress(t, kt, ke)
    row("single bond through the calculator, paper cycle: σ vs closed form (/ max |σ|)",
        rel(sig, ex), "1e-12")
    row("… its force vs −a_b σ (relative)",
        float(np.max(np.abs(np.array(force) + DEFAULT_BOND_AREA * np.array(sig))
                     / np.abs(DEFAULT_BOND_AREA * np.array(sig)).max())), "1e-13")
    chain = Atoms("C2", positions=[[0, 0, 0], [3000, 0, 0]], cell=[6000, 40000, 1000],
                  pbc=(True, True, False), tags=[0, 1])
    chain.info["radius"] = 500.0
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "chain.traj"
        run_strain(chain, path, Protocol.paper(), horizon=3000.5, prony=TWO,
                   calculator=dict(cutoff=2500.0), progress=io.StringIO())
        frames = [read_frame(path, k, rigid=False, state=True)
                  for k in range(readable_frames(path))]
    tt = np.array([f.info["time"] for f in frames])
    ex = TWO.piecewise_linear_stress(tt, kt, ke)
    total = np.array([f.info["bond_stress_sum"] for f in frames])
    row("bond chain through the runner (deform, minimise, advance), full paper protocol: "
        "Σ|σ| vs closed form (/ max)", rel(total, 2 * np.abs(ex)), "1e-12")
    st = [BondState.fromdict(f.info["bonds"]) for f in frames]
    row("… its virial stress σ_xx vs 2 a_b σ r / V (relative)",
        max(abs(f.get_stress()[0] - 2 * DEFAULT_BOND_AREA * s.stress()[0] * 3000
                * f.info["stretch"] / f.get_volume()) for f, s in zip(frames, st))
        / max(abs(f.get_stress()[0]) for f in frames), "1e-11")


if __name__ == "__main__":
    print("| check | measured | bound in the tests |\n|---|---|---|")
    prony_rows()
    bond_rows()
    fd_rows()
