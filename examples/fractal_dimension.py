"""Grow DLA clusters in 2D and 3D, fit their mass–radius fractal dimension, and draw the fits.

    python examples/fractal_dimension.py [--seeds 20] [--outdir docs/figures]

Prints one row per cluster (dimension, size, seed, D from the growth history Rg(k) — the
estimator of ``fractal_dimension`` — and D from N(<r) about the seed, wall and CPU time) and
the mean ± standard deviation per dimension and size; writes ``dla_fractal_2d.png`` and
``dla_fractal_3d.png`` (N(<r) and k against Rg(k) with the fitted lines, and the largest
cluster of seed 0 drawn as discs of the true radius, a projection in 3D).
"""
import argparse
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import PatchCollection
from matplotlib.patches import Circle

from ase_vdwcomposite.build.dla import dla_aggregate, fractal_fit

RADIUS = 500.0  # Å, the paper's particle radius


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=20, help="clusters per dimension and size")
    ap.add_argument("--sizes-2d", type=int, nargs="+", default=[1000, 2000, 5000])
    ap.add_argument("--sizes-3d", type=int, nargs="+", default=[1000, 3000])
    ap.add_argument("--outdir", default="docs/figures", help="directory of the PNG figures")
    a = ap.parse_args(argv)

    t0 = time.perf_counter()
    dla_aggregate(10, RADIUS, 2, rng=0)
    print(f"first call (numba compile or cache load): {time.perf_counter() - t0:.2f} s\n")

    print(f"{'dim':>3} {'n':>6} {'seed':>4} {'D (Rg(k))':>9} {'D (N(<r))':>9} "
          f"{'wall s':>7} {'cpu s':>6}")
    kept, summary = {}, []
    for dim, sizes in ((2, a.sizes_2d), (3, a.sizes_3d)):
        for n in sizes:
            rows = []
            for seed in range(a.seeds):
                w, c = time.perf_counter(), time.process_time()
                pos = dla_aggregate(n, RADIUS, dim, rng=seed)
                w, c = time.perf_counter() - w, time.process_time() - c
                gyr = fractal_fit(pos, RADIUS, "gyration")
                cen = fractal_fit(pos, RADIUS, "seed")
                rows.append((gyr["dimension"], cen["dimension"], w, c))
                print(f"{dim:>3} {n:>6} {seed:>4} {rows[-1][0]:>9.3f} {rows[-1][1]:>9.3f} "
                      f"{w:>7.3f} {c:>6.3f}")
                if seed == 0 and n == max(sizes):
                    kept[dim] = (pos, gyr, cen)
            summary.append((dim, n, np.array(rows)))
    print(f"\n{'dim':>3} {'n':>6} {'clusters':>8} {'D (Rg(k))':>13} {'D (N(<r))':>13} "
          f"{'mean cpu s':>10}")
    for dim, n, rows in summary:
        print(f"{dim:>3} {n:>6} {len(rows):>8} {rows[:, 0].mean():>7.3f} ± {rows[:, 0].std():.3f}"
              f" {rows[:, 1].mean():>7.3f} ± {rows[:, 1].std():.3f} {rows[:, 3].mean():>10.3f}")
    print("(± is the standard deviation between clusters; accepted DLA values: 1.71 in 2D, "
          "2.50 in 3D)")

    outdir = Path(a.outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    for dim, (pos, gyr, cen) in kept.items():
        path = outdir / f"dla_fractal_{dim}d.png"
        figure(dim, pos, gyr, cen).savefig(path, dpi=80)
        print(f"wrote {path} ({path.stat().st_size // 1024} KB)")


def figure(dim, pos, gyr, cen):
    fig, axes = plt.subplots(1, 3, figsize=(13.5, 4.4))
    n = len(pos)
    for ax, fit, xlabel, title in (
            (axes[0], cen, "distance r from the seed / 2R", "N(<r) about the seed"),
            (axes[1], gyr, "radius of gyration Rg(k) / 2R", "growth history: k against Rg(k)")):
        x = fit["size"] / (2 * RADIUS)
        keep = x > 0
        ax.loglog(x[keep], fit["mass"][keep], lw=1, color="0.5", label="cluster")
        fx = fit["fit_size"] / (2 * RADIUS)
        ax.loglog(fx, fit["fit_mass"], "o", ms=3, color="C0", label="points fitted")
        ax.loglog(fx, fit["prefactor"] * fx ** fit["dimension"], "-", color="C3",
                  label=f"fit: D = {fit['dimension']:.3f}")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("number of particles")
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=8, loc="upper left")
    ax = axes[2]
    span = np.abs(pos[:, :2]).max() + RADIUS
    draw_discs(ax, pos, (-span, span), (-span, span))
    # a zoom 12 diameters wide about the seed, where the discs are visible
    zoom = ax.inset_axes([0.0, 0.0, 0.33, 0.33])
    c, w = pos[0, :2], 12 * RADIUS
    draw_discs(zoom, pos, (c[0] - w, c[0] + w), (c[1] - w, c[1] + w))
    zoom.plot(*c, "+", color="r", ms=6)
    zoom.set_xticks([])
    zoom.set_yticks([])
    ax.set_xlabel("x / Å")
    ax.set_ylabel("y / Å")
    ax.set_title(f"{n} particles, R = {RADIUS:g} Å" + (" (xy projection)" if dim == 3 else "")
                 + "\ncolour: attachment order; inset: seed (+), 24 R wide", fontsize=9)
    ax.ticklabel_format(style="sci", scilimits=(0, 0))
    fig.suptitle(f"off-lattice DLA in {dim}D, seed 0", fontsize=11)
    fig.tight_layout()
    return fig


def draw_discs(ax, pos, xlim, ylim):
    """Particles as discs of radius R (xy projection in 3D, the nearest on top), coloured by
    the order of attachment."""
    n = len(pos)
    order = np.arange(n) if pos.shape[1] == 2 else np.argsort(pos[:, 2])
    discs = PatchCollection([Circle(pos[k, :2], RADIUS) for k in order], cmap="viridis",
                            linewidths=0)
    discs.set_array(order / n)
    ax.add_collection(discs)
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")


if __name__ == "__main__":
    main()
