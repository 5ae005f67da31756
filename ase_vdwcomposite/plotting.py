"""Every figure of the package (matplotlib), in one place.

Figures are ``matplotlib.figure.Figure`` objects, built without pyplot and without touching
``rcParams``: importing or using this module changes no global state.

* pictures of 2D frames — particles as discs of true radius, coloured by aggregate or any label,
  periodic images, cell outline: :func:`plot_structure`, :func:`save_structure`;
* the analysis — :func:`measure_figure` (a measure against time, the protocol shaded, one panel
  per conduction model or table), :func:`structure_figure` (particles coloured by electrical
  cluster), :func:`convergence_figure` (k̄ and ρ̄ against the minimiser's gtol);
* the paper's experiments — :func:`strain_figure` (Figure 4), :func:`stress_figure` (Figure 6),
  :func:`models_figure` (Figure 7), :func:`system1_figures` (Figures 2 and 3).

:func:`save_figure` writes PNG and PDF.
"""
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon

from .analysis.trajectory import column_name
from .geometry import Scene, particle_radius


# --- pictures of frames ------------------------------------------------------------------------
def label_colours(labels, cmap="tab20"):
    """RGBA colours (N, 4) for integer labels (e.g. tags): a qualitative colormap cycled, labels
    numbered in order of first appearance so neighbouring ids differ."""
    import matplotlib

    labels = np.asarray(labels)
    _, inv = np.unique(labels, return_inverse=True)
    cm = matplotlib.colormaps[cmap]
    n = getattr(cm, "N", 20)
    return cm(inv.reshape(-1) % n)


def plot_structure(atoms, ax=None, radius=None, labels=None, colours=None, images=True,
                   cell=True, edgecolour="k", linewidth=0.2, title=None, length_unit="nm"):
    """Draw a 2D frame: discs of radius ``radius`` (Å; default ``atoms.info['radius']``).

    Parameters
    ----------
    atoms : ase.Atoms
        A 2D scene (z = 0, pbc[2] False); 3D frames raise ``ValueError``.
    ax : matplotlib Axes, optional
        Drawn on; a new figure is made when omitted.
    labels : (N,) int, optional
        Colour classes (default: tags, i.e. aggregates); e.g. electrical clusters.
    colours : (N, 3|4) array, optional
        Explicit per-atom colours instead of ``labels``.
    images : bool
        Also draw the periodic images of discs that cross the cell edge, clipped to the cell.
    cell : bool
        Draw the cell outline.
    length_unit : {"nm", "Å"}
        Unit of the axes.

    Returns the axes.
    """
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle, Polygon

    scene = Scene.from_atoms(atoms)
    if scene.dim != 2:
        raise ValueError("plot_structure draws 2D frames (z = 0, pbc[2] False); for 3D use "
                         "ase.visualize.plot.plot_atoms(atoms, radii=...)")
    radius = particle_radius(atoms, radius)
    scale = {"nm": 0.1, "Å": 1.0}[length_unit]
    if colours is None:
        colours = label_colours(atoms.get_tags() if labels is None else labels)
    colours = np.asarray(colours)
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 6))
    pos, lattice = scene.positions, scene.cell
    frac = pos @ np.linalg.inv(lattice)
    frac -= np.floor(frac)
    shifts = [(0, 0)]
    if images:
        shifts = [(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1) if scene.pbc[0] or i == 0
                  if scene.pbc[1] or j == 0]
    corners = np.array([[0, 0], [1, 0], [1, 1], [0, 1]]) @ lattice * scale
    clip = Polygon(corners, closed=True, facecolor="none", edgecolor="none")
    ax.add_patch(clip)
    width = np.linalg.norm(lattice, axis=1)
    margin = radius / width
    for s in shifts:
        f = frac + s
        keep = np.all((f > -margin) & (f < 1 + margin), axis=1) if s != (0, 0) else slice(None)
        centres = (f[keep] @ lattice) * scale
        discs = [Circle(c, radius * scale) for c in centres]
        coll = PatchCollection(discs, facecolors=colours[keep], edgecolors=edgecolour,
                               linewidths=linewidth)
        if images:
            coll.set_clip_path(clip)
        ax.add_collection(coll)
    if cell:
        ax.add_patch(Polygon(corners, closed=True, fill=False, edgecolor="0.3", lw=0.8))
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    pad = 0.0 if images else radius * scale
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel(f"x ({length_unit})")
    ax.set_ylabel(f"y ({length_unit})")
    if title is not None:
        ax.set_title(title)
    return ax


def save_structure(atoms, path, dpi=150, **kwargs):
    """Draw ``atoms`` with :func:`plot_structure` and save to ``path`` (PNG, PDF, ...)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6))
    plot_structure(atoms, ax=ax, **kwargs)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


# --- the analysis ------------------------------------------------------------------------------
# mathtext, so that the bars of k̄, σ̄, ρ̄ render in every font
SYMBOLS = {"kbar": r"$\bar{k}$", "sigmabar": r"$\bar{\sigma}$", "rhobar": r"$\bar{\rho}$",
           "inverse_kbar": r"$1/\bar{k}$", "conductance_x": "$G_x$", "conductance_y": "$G_y$",
           "conductance_z": "$G_z$", "n_components": "components",
           "largest_component": "largest cluster"}
#: What the shaded bands of :func:`shade_protocol` mean (legend entries).
PHASE_NAMES = ("stretching (strain rising)", "releasing (strain falling)")


def model_title(label):
    """A panel title for a conduction-model label: ``threshold_3nm`` → "tunnelling threshold
    3 nm", ``simmons_1eV`` → "Simmons tunnelling, ΔE = 1 eV" (other labels as they are)."""
    if label.startswith("threshold_") and label.endswith("nm"):
        return f"tunnelling threshold {label[len('threshold_'):-2]} nm"
    if label.startswith("simmons_") and label.endswith("eV"):
        return f"Simmons tunnelling, ΔE = {label[len('simmons_'):-2]} eV"
    return label


def label_unit(label, measure):
    """Unit of ``measure`` for the model ``label``: conductances are counts ("1") for
    thresholds, S for Simmons; None when unknown."""
    from .analysis.trajectory import model_units

    g = "S" if label and label.startswith("simmons_") else "1" if label else None
    if g is None:
        return None
    if measure == "inverse_kbar":
        return f"1/{g}" if g != "1" else "1"
    units = model_units(g)  # the CSV columns' units ("" dimensionless)
    return (units[measure] or "1") if measure in units else None
LOADING, UNLOADING = "#f4d6b0", "#c9dff2"


def save_figure(fig, path, dpi=150):
    """Write ``fig`` as ``<path>.png`` and ``<path>.pdf`` (a suffix of ``path`` is dropped);
    returns the two paths."""
    path = Path(path)
    stem = path.with_suffix("") if path.suffix.lower() in (".png", ".pdf") else path
    out = [stem.with_suffix(".png"), stem.with_suffix(".pdf")]
    for p in out:
        p.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(p, dpi=dpi)
    return out


def shade_protocol(ax, t, strain, rtol=1e-9, legend=True):
    """Shade the intervals where ``strain`` rises (loading) and falls (unloading); with
    ``legend``, the first band of each kind carries its :data:`PHASE_NAMES` entry."""
    t = np.asarray(t, dtype=float)
    strain = np.asarray(strain, dtype=float)
    if t.size < 2 or not np.isfinite(strain).any():
        return
    step = np.diff(strain)
    tol = rtol * max(np.nanmax(np.abs(strain)), 1e-300)
    sign = np.where(step > tol, 1, np.where(step < -tol, -1, 0))
    start = 0
    named = set()
    for k in range(1, sign.size + 1):
        if k == sign.size or sign[k] != sign[start]:
            if sign[start] != 0:
                kind = 0 if sign[start] > 0 else 1
                label = PHASE_NAMES[kind] if legend and kind not in named else None
                named.add(kind)
                ax.axvspan(t[start], t[k], color=(LOADING, UNLOADING)[kind], lw=0, zorder=0,
                           label=label)
            start = k


def _values(table, measure, label):
    """(mean, sem or None) of a measure column in a run or an ensemble table."""
    if measure == "inverse_kbar":
        mean, sem = _values(table, "kbar", label)
        with np.errstate(divide="ignore"):
            inv = 1.0 / mean
        return inv, None if sem is None else sem / mean**2
    name = column_name(measure, label)
    if name in table:
        return table[name], None
    mean, sem = column_name(name, stat="mean"), column_name(name, stat="sem")
    if mean in table:
        return table[mean], table[sem] if sem in table else None
    raise KeyError(f"the table has no column {name!r} (nor {mean!r}); labels: "
                   f"{table.labels()}")


def plot_measure(ax, table, measure="rhobar", label=None, time="time", band=True,
                 **line_kw):
    """Draw one measure against ``time`` on ``ax`` (mean ± sem band for an ensemble table).

    ``label`` is the conduction model's label (default the table's first).  Returns the line.
    """
    label = label or table.labels()[0]
    t = table[time] if time in table else table["frame"]
    y, sem = _values(table, measure, label)
    (line,) = ax.plot(t, y, **line_kw)
    if band and sem is not None:
        ok = np.isfinite(sem)
        ax.fill_between(t[ok], (y - sem)[ok], (y + sem)[ok], color=line.get_color(),
                        alpha=0.25, lw=0)
    return line


def measure_figure(tables, measure="rhobar", labels=None, titles=None, logy=None,
                   unit=None, ncols=None, time="time", strain="strain", panel_size=(4.2, 3.0),
                   title=None):
    """One panel per conduction model (one table) or per table (several), protocol shaded.

    Parameters
    ----------
    tables : Table or dict {title: Table}
        A run or ensemble table (panels: its model labels, or ``labels``), or several
        (panels: the tables, e.g. densities; the model ``labels[0]`` or each table's first).
    measure : str
        Measure name (``"rhobar"``, ``"kbar"``, ``"inverse_kbar"``, ``"conductance_x"`` …).
    logy : bool, optional
        Logarithmic y axis (default for ρ̄, σ̄ and conductances).
    unit : str, optional
        Unit for the y label.
    titles : sequence of str, optional
        Panel titles (default the model labels or the dict keys); ``title`` the figure's.
    """
    if isinstance(tables, dict):
        panels = [(name, t, (labels or [None])[0]) for name, t in tables.items()]
    else:
        chosen = labels or tables.labels()
        panels = [(lab, tables, lab) for lab in chosen]
    if titles is not None:
        panels = [(name, t, lab) for name, (_, t, lab) in zip(titles, panels)]
    else:
        panels = [(model_title(name), t, lab) for name, t, lab in panels]
    n = len(panels)
    ncols = ncols or min(n, 3)
    nrows = -(-n // ncols)
    fig = Figure(figsize=(panel_size[0] * ncols, panel_size[1] * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    if logy is None:
        logy = measure in ("rhobar", "sigmabar") or measure.startswith("conductance")
    for k, (ax, (name, table, lab)) in enumerate(zip(axes.flat, panels)):
        u = unit if unit is not None else label_unit(lab, measure)
        ylab = SYMBOLS.get(measure, measure) + (f" ({u})" if u and u != "1" else "")
        tcol = time if time in table else "frame"
        if strain in table:
            shade_protocol(ax, table[tcol], table[strain])
        plot_measure(ax, table, measure, lab, time=tcol, color="k", lw=1.2)
        if logy:
            ax.set_yscale("log")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("time (s)" if tcol == "time" else "frame")
        ax.set_ylabel(ylab)
        if k == 0 and strain in table:
            ax.legend(fontsize=7)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def structure_figure(atoms, conduction=None, radius=None, ax=None, contacts=True,
                     cmap="tab10", size=6.0):
    """Snapshot of a 2D frame: particles coloured by electrical cluster.

    Clusters (connected components of aggregates under ``conduction``) get colours by size,
    largest first; aggregates without contacts are grey.  Contacts are drawn as black
    segments, the periodic cell as a dashed outline.  Positions are wrapped into the cell.
    Returns the Figure (``ax``'s when given).
    """
    from .analysis.network import electrical_network
    from .analysis.resistance import components

    net = electrical_network(atoms, conduction, radius)
    c = net.contacts
    if ax is None:
        fig = Figure(figsize=(size, size), layout="constrained")
        ax = fig.subplots()
    else:
        fig = ax.figure
    a, b, _ = net.aggregate_conductances()
    _, label = components(net.n_aggregates, a, b)
    sizes = np.bincount(label)
    rank = np.empty(sizes.size, dtype=np.int64)
    rank[np.argsort(-sizes, kind="stable")] = np.arange(sizes.size)
    colours = colormaps[cmap]
    agg_rank = rank[label]
    agg_colour = [colours(r % colours.N) if sizes[label[k]] > 1 else (0.75, 0.75, 0.75, 1.0)
                  for k, r in enumerate(agg_rank)]
    pos = c.unwrapped_nd[:, :2]
    cell = c.cell[:2, :2]
    frac = pos @ np.linalg.inv(cell)
    frac[:, c.pbc[:2]] %= 1.0
    pos = frac @ cell
    circles = [Circle(p, c.radius) for p in pos]
    ax.add_collection(PatchCollection(circles, facecolor=[agg_colour[k] for k in c.aggregate_n],
                                      edgecolor="none"))
    if contacts and net.pair_p.size:
        i, j = c.i_p[net.pair_p], c.j_p[net.pair_p]
        vec = (c.unwrapped_nd[j] - c.unwrapped_nd[i] + c.winding_pd[net.pair_p] @ c.cell)[:, :2]
        seg = np.stack([pos[i], pos[i] + vec], axis=1)
        ax.add_collection(LineCollection(seg, colors="k", linewidths=0.8))
    corners = np.array([[0, 0], cell[0], cell[0] + cell[1], cell[1]])
    ax.add_patch(Polygon(corners, closed=True, fill=False, ls="--", lw=0.8, ec="0.4"))
    lo = corners.min(axis=0) - 2 * c.radius
    hi = corners.max(axis=0) + 2 * c.radius
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (Å)")
    ax.set_ylabel("y (Å)")
    n_clusters = int(np.sum(sizes > 1))
    ax.set_title(f"{net.model.label}: {n_clusters} clusters, largest {sizes.max()} of "
                 f"{net.n_aggregates} aggregates", fontsize=10)
    return fig


def convergence_figure(table, x="gtol", label=None, measures=("kbar", "rhobar"),
                       panel_size=(4.2, 3.2)):
    """Measures against the gradient tolerance (log x axis, decreasing to the right)."""
    label = label or table.labels()[0]
    fig = Figure(figsize=(panel_size[0] * len(measures), panel_size[1]), layout="constrained")
    axes = fig.subplots(1, len(measures), squeeze=False)[0]
    for ax, m in zip(axes, measures):
        y, sem = _values(table, m, label)
        xs = table[x] if x in table else table[column_name(x, stat="mean")]
        ax.plot(xs, y, "o-", color="k", ms=3)
        if sem is not None and np.isfinite(sem).any():
            ax.errorbar(xs, y, yerr=sem, fmt="none", ecolor="0.5")
        ax.set_xscale("log")
        ax.invert_xaxis()
        if m in ("rhobar", "sigmabar"):
            ax.set_yscale("log")
        ax.set_xlabel(x)
        ax.set_ylabel(SYMBOLS.get(m, m))
    fig.suptitle(label, fontsize=10)
    return fig


# --- the paper's experiments -------------------------------------------------------------------
#: PNG resolution: 10-inch figures are 1500 px wide, what a paper or a slide needs.
DPI = 150


def save_png(fig, path):
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def _band(ax, t, y, e, **kw):
    line, = ax.plot(t, y, **kw)
    if e is not None and np.isfinite(e).any():
        ax.fill_between(t, y - e, y + e, color=line.get_color(), alpha=0.2, lw=0)
    return line


def _geo(summary):
    """Geometric mean of ρ̄ over runs and its ±1 SEM band (from the mean of log10 ρ̄)."""
    m, e = summary["log10_rhobar"], summary["log10_rhobar_sem"]
    e = np.where(np.isfinite(e), e, 0.0)
    return 10.0 ** m, 10.0 ** (m - e), 10.0 ** (m + e)


def _geo_band(ax, t, summary, relative=False, alpha=0.2, **kw):
    """The geometric-mean ρ̄ and its band; ``relative`` divides both by the first value."""
    y, lo, hi = _geo(summary)
    scale = y[0] if relative else 1.0
    line, = ax.plot(t, y / scale, **kw)
    ax.fill_between(t, lo / scale, hi / scale, color=line.get_color(), alpha=alpha, lw=0)
    return line


# --- strain ------------------------------------------------------------------------------------
def strain_figure(cases, label):
    """The paper's Figure 4: 1/k̄ and ρ̄ against time per density (mean ± SEM over seeds;
    ρ̄ as the geometric mean)."""
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    for c in cases:
        s = c["summaries"][label]
        name = f"{c['case'].fraction:.0%} ({len(c['runs'])} seeds)"
        _band(ax1, s["time"], s["inverse_kbar"], s["inverse_kbar_sem"], label=name)
        _geo_band(ax2, s["time"], s, label=name)
    s = cases[0]["summaries"][label]
    for ax in (ax1, ax2):
        shade_protocol(ax, s["time"], s["strain"])
        ax.set_xlabel("time (s)")
    ax1.set_ylabel(SYMBOLS["inverse_kbar"] + ", mean ± SEM over seeds")
    ax2.set_ylabel(SYMBOLS["rhobar"] + " (1/Å), geometric mean ± SEM")
    ax2.set_yscale("log")
    ax1.legend(fontsize=8)
    ax1.set_title(f"connectivity ({model_title(label)})", fontsize=10)
    ax2.set_title(f"resistivity measure ({model_title(label)})", fontsize=10)
    if cases[0]["case"].dim == 3:
        fig.suptitle(f"3D, {cases[0]['case'].fraction_name}s as labelled", fontsize=10)
    return fig


def stress_figure(case, label, phases, fits):
    """The paper's Figure 6: total bond stress and ρ̄ against time with their Prony fits."""
    s = case["summaries"][label]
    t = s["time"]
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    _band(ax1, t, s["stress"], s["stress_sem"], label="Σ|σ_b| (mean ± SEM)", color="C0")
    _band(ax2, t, s["rhobar"], s["rhobar_sem"], label=SYMBOLS["rhobar"] + " (mean ± SEM)",
          color="C3")
    for ax, key in ((ax1, "stress"), (ax2, "rhobar")):
        f = fits[key].get(1)
        if f is not None:
            for k, (a, b) in enumerate(f.segments):
                tt = np.linspace(a, b, 200)
                ax.plot(tt, f.predict(tt, k), "k--", lw=1,
                        label="Prony fit, 1 term" if k == 0 else None)
        shade_protocol(ax, t, s["strain"])
        ax.set_xlabel("time (s)")
        ax.legend(fontsize=8)
    ax1.set_ylabel("total bond stress Σ|σ_b| (MPa)")
    ax2.set_ylabel(SYMBOLS["rhobar"] + " (1/Å)")
    c = case["case"]
    fig.suptitle(f"{c.fraction:.0%} {c.fraction_name}, {len(case['runs'])} seeds, "
                 f"{model_title(label)}", fontsize=10)
    return fig


def models_figure(case, models):
    """The paper's Figure 7: ρ̄/ρ̄(0) and (1/k̄)/(1/k̄)(0) against time for each model."""
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    for label in models:
        s = case["summaries"][label]
        _geo_band(ax1, s["time"], s, relative=True, alpha=0.15, label=model_title(label))
        ik = s["inverse_kbar"]
        ax2.plot(s["time"], ik / ik[0], label=model_title(label))
    s = case["summaries"][next(iter(models))]
    for ax in (ax1, ax2):
        shade_protocol(ax, s["time"], s["strain"])
        ax.set_xlabel("time (s)")
        ax.set_yscale("log")
    ax1.set_ylabel(r"$\bar{\rho}/\bar{\rho}(0)$, geometric mean")
    ax2.set_ylabel(r"$(1/\bar{k})\,/\,(1/\bar{k})(0)$")
    ax1.legend(fontsize=7)
    fig.suptitle(f"{case['case'].fraction:.0%} {case['case'].fraction_name}, "
                 f"{len(case['runs'])} seeds",
                 fontsize=10)
    return fig


def system1_figures(result):
    """Figure 2 (structure before and after minimisation, first seed) and Figure 3 (k̄ and ρ̄
    against gtol — the first state below each — down to the verified minimum, every seed and
    the mean)."""
    from ase.io import read

    seed = min(result["tables"])
    frames = read(result["paths"][seed], ":")
    f2 = Figure(figsize=(10, 5), layout="constrained")
    a, b = f2.subplots(1, 2)
    plot_structure(frames[0], ax=a, title="random sequential adsorption")
    last = frames[-1].info
    what = "verified minimum" if last.get("verified") else "end of the run"
    plot_structure(frames[-1], ax=b, title=f"{what} (‖g‖ = {last['gradient_norm']:.2g} eV/Å)")
    f3 = Figure(figsize=(10, 3.8), layout="constrained")
    axes = f3.subplots(1, 2)
    gt, k, r = system1_columns(result)
    for ax, vals, name in ((axes[0], k, SYMBOLS["kbar"] + " (mean weighted degree, 3 nm)"),
                           (axes[1], r, SYMBOLS["rhobar"] + " (1/Å, 3 nm)")):
        ax.plot(gt, vals.T, color="0.7", lw=0.8)
        if vals is r:
            with np.errstate(divide="ignore"):
                m = 10 ** np.nanmean(np.log10(vals), axis=0)
        else:
            m = np.nanmean(vals, axis=0)
        ax.plot(gt[:-1], m[:-1], "o-", color="C3",
                label="mean" + (" (geometric)" if vals is r else "") + ", first state "
                "below gtol")
        ax.plot(gt[-1:], m[-1:], "*", ms=12, color="C3", label="verified minimum")
        ax.set_xscale("log")
        ax.invert_xaxis()
        ax.set_xticks(gt, ["start"] + [f"{g:g}" for g in gt[1:-1]] + ["min"], minor=False)
        ax.minorticks_off()
        ax.set_xlabel("gtol, eV/Å (0.01 eV/nm = 1e-3 eV/Å)")
        ax.set_ylabel(name)
        ax.legend(fontsize=7)
    axes[1].set_yscale("log")
    return f2, f3


def system1_columns(result):
    """x positions (start one decade above the first checkpoint, the minimum one below the
    last), k̄ and ρ̄ per seed (rows) and frame (columns)."""
    label = result["label"]
    seeds = sorted(result["tables"])
    stages = result["stages"][seeds[0]]
    gt = np.array([np.nan] + [s["gtol"] for s in stages[:-1]] + [np.nan])
    gt[0] = gt[1] * 10
    gt[-1] = gt[-2] / 10
    k = np.array([result["tables"][s][f"{label}:kbar"] for s in seeds])
    r = np.array([result["tables"][s][f"{label}:rhobar"] for s in seeds])
    return gt, k, r
