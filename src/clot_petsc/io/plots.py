"""Figures of a run, remade from its saved results alone (``plot RUN_DIR``).

* ``snapshots.png``: the clot (beads, intact bonds; emboli ringed in orange, debris in
  grey) over the
  velocity magnitude at the saved field steps (at most :data:`MAX_PANELS`, evenly
  thinned);
* ``boundary_speed.png``: mean speed of the boundary beads against step and against
  physical time (thesis Figs 4.1, 4.14, 4.23, 4.24);
* ``bonds_emboli.png``: bonds intact, emboli and debris formed against physical time;
* ``obstacle.png``: drag and lift of a tethered obstacle;
* ``wall_shear_stress.png`` and ``wall_shear_stress.csv``: the wall shear stress (Pa)
  along both walls at every saved field step, from the u velocity next to the walls
  (:func:`wall_shear_stress`);
* ``adhesion.png``: the clot's load on the wall and its anchors' share against physical time,
  in N per metre of depth and in N for the depth the 2-D clot stands for
  (:func:`adhesion_force`).
* ``stress.png``: the clot's stress (Pa: the mean von Mises stress, the largest von
  Mises and principal stresses and the smallest principal stress of its triangles) and
  its largest bond strain against physical time (:func:`clot_stress`).

Of a sweep (:func:`sweep_figures`, :func:`detachment_map`): ``sweep_panels.png``,
``sweep_speed.png`` and the detachment map ``detachment_map.png``.
"""
from __future__ import annotations

import csv
import glob
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; no display needed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .fields import read_fields  # noqa: E402


def _read_csv(path):
    """The columns of a diagnostics file as float arrays; a cell left empty (a column
    that a restart from an older version's checkpoint added) reads as NaN."""
    with open(path) as f:
        rows = list(csv.DictReader(f))
    cols = list(dict.fromkeys(k for r in rows for k in r))
    return {k: np.array([float(r.get(k) or "nan") for r in rows]) for k in cols}


def _free_beads(d, min_area=0.0):
    """Masks (emboli, debris) of the active beads of a fields file that no chain of
    intact bonds ties to a wall anchor, for drawing them large: beads of free pieces
    whose size (the beads' ``bead_area`` shares) is at least ``min_area``, and of the
    smaller ones (a file without the shares: every free bead an embolus's)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    n = len(d["beads"])
    b = d["bonds"][d["bond_alive"].astype(bool)]
    g = coo_matrix((np.ones(len(b)), (b[:, 0], b[:, 1])), shape=(n, n))
    k, lab = connected_components(g, directed=False)
    anchored = np.zeros(k, dtype=bool)
    anchored[lab[d["bead_kind"] == 2]] = True      # clot.kinds.ANCHOR
    free = d["bead_active"].astype(bool) & ~anchored[lab]
    if "bead_area" not in d:
        return free, np.zeros(n, dtype=bool)
    big = np.bincount(lab, weights=d["bead_area"], minlength=k)[lab] >= min_area
    return free & big, free & ~big


def _min_area(run_dir, attrs):
    """``clot.embolus_min_area`` of a run (0 where its scene cannot be read)."""
    try:
        return float(run_scene(run_dir, attrs)["clot"]["embolus_min_area"])
    except Exception:   # a file without a readable scene, or one without the key
        return 0.0


#: most panels in snapshots.png: more saved steps are thinned evenly (first and last kept)
MAX_PANELS = 8


def snapshots(run_dir, out=None):
    files = sorted(glob.glob(str(Path(run_dir) / "fields_[0-9]*.h5")))
    final = Path(run_dir) / "fields_final.h5"
    if final.exists():
        files.append(str(final))
    if not files:
        return None
    if len(files) > MAX_PANELS:
        keep = np.unique(np.round(np.linspace(0, len(files) - 1, MAX_PANELS)).astype(int))
        files = [files[k] for k in keep]
    n = len(files)
    cols = 2 if n > 1 else 1
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(7 * cols, 1.9 * rows + 0.6), squeeze=False)
    data = [read_fields(p) for p in files]
    speeds = [np.hypot(d["u_cell"], d["v_cell"]) for d, _ in data]
    vmax = max(max(float(s.max()) for s in speeds), 1e-12)  # one colour scale for all
    for ax, (d, attrs), speed in zip(axes.ravel(), data, speeds):
        im = ax.imshow(speed, origin="lower", extent=(0, attrs["lx"], 0, attrs["ly"]),
                  cmap="viridis", vmin=0, vmax=vmax, aspect="equal")
        if "beads" in d:
            X, act = d["beads"], d["bead_active"].astype(bool)
            b = d["bonds"][d["bond_alive"].astype(bool)]
            segs = np.stack([X[b[:, 0]], X[b[:, 1]]], axis=1)
            from matplotlib.collections import LineCollection
            ax.add_collection(LineCollection(segs, colors="w", linewidths=0.3, alpha=0.8))
            ax.plot(X[act, 0], X[act, 1], ".", color="r", ms=1.0)
            emb, deb = _free_beads(d, _min_area(run_dir, attrs))
            if emb.any():
                ax.plot(X[emb, 0], X[emb, 1], "o", mfc="none", mec="orange", ms=6, mew=1.2)
            if deb.any():
                ax.plot(X[deb, 0], X[deb, 1], "o", mfc="none", mec="0.75", ms=4, mew=0.8)
        ax.set_title(_time_label(run_dir, attrs), fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    fig.tight_layout()
    fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8, label="|u|")
    out = out or Path(run_dir) / "snapshots.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _time_label(run_dir, attrs):
    """'step N, t = ... (... ms)': the dimensionless and, where the scene is known, the
    physical time of a fields file."""
    text = f"step {int(attrs['step'])}, t = {attrs['t']:.3g}"
    try:
        T = physical_scales(run_scene(run_dir, attrs))["T"]
    except Exception:   # a file without a readable scene: the dimensionless time only
        return text
    return text + f" ({attrs['t'] * T * 1e3:.1f} ms)"


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def boundary_speed(run_dir):
    p = Path(run_dir) / "diagnostics.csv"
    if not p.exists():
        return None
    d = _read_csv(p)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.4))
    a.semilogy(d["step"], d["mean_boundary_speed"])
    a.set_xlabel("step")
    a.set_ylabel("mean boundary-bead speed")
    b.semilogy(d["t_phys"], d["mean_boundary_speed"])
    b.set_xlabel("physical time (s)")
    for ax in (a, b):
        ax.grid(alpha=0.3)
    return _save(fig, Path(run_dir) / "boundary_speed.png")


def bonds_emboli(run_dir):
    p = Path(run_dir) / "diagnostics.csv"
    if not p.exists():
        return None
    d = _read_csv(p)
    fig, a = plt.subplots(figsize=(6, 3.4))
    a.plot(d["t_phys"], d["bonds_alive"], "C0")
    a.set_xlabel("physical time (s)")
    a.set_ylabel("bonds intact", color="C0")
    b = a.twinx()
    b.step(d["t_phys"], d["emboli"] + d["emboli_exited"], "C3", where="post",
           label="emboli")
    if "debris" in d:   # (free pieces below clot.embolus_min_area)
        b.step(d["t_phys"], d["debris"] + d["debris_exited"], "C7", where="post",
               ls="--", label="debris")
        b.legend(loc="center right", fontsize=8)
    b.set_ylabel("emboli, debris (formed)", color="C3")
    return _save(fig, Path(run_dir) / "bonds_emboli.png")


def obstacle(run_dir):
    p = Path(run_dir) / "obstacle.csv"
    if not p.exists():
        return None
    d = _read_csv(p)
    fig, a = plt.subplots(figsize=(6, 3.4))
    a.plot(d["t"], d["drag"], label="drag")
    a.plot(d["t"], d["lift"], label="lift")
    a.set_xlabel("t")
    a.legend()
    return _save(fig, Path(run_dir) / "obstacle.png")


# ------------------------------------------------------------- physical outputs
def run_scene(run_dir, attrs=None):
    """The resolved scene of a run (a nested dict): from a fields file's ``scene``
    attribute when given, else from ``RUN_DIR/scene.toml``; None when neither exists."""
    import tomllib
    text = (attrs or {}).get("scene")
    if text is None:
        p = Path(run_dir) / "scene.toml"
        if not p.exists():
            return None
        text = p.read_text()
    if isinstance(text, bytes):
        text = text.decode()
    return tomllib.loads(str(text))


def physical_scales(scene):
    """``dict(L, U, T, rho, mu, force, depth)`` of a resolved scene, in SI.

    L, U, T as the run used them (:class:`clot_petsc.units.Scales` from ``flow.Re`` and
    ``[units]``: for a physical scene L = H and U its mean velocity, docs/scenes.md);
    ``force`` = rho U^2 L, the scale of a dimensionless force per unit depth in N/m;
    ``depth`` = 1 m / ``clot.stiffness_factor``, the out-of-plane depth the 2-D clot
    stands for (docs/model.md, 'Physical units and the out-of-plane depth').
    """
    from ..units import Scales
    u = scene["units"]
    s = Scales.from_reynolds(scene["flow"]["Re"], rho=u["rho"], mu=u["mu"], D=u["D"],
                             Q=u["Q"], kappa=u["kappa"], eta=u["eta"])
    factor = float(scene.get("clot", {}).get("stiffness_factor", 1.0) or 1.0)
    return dict(L=s.L, U=s.U, T=s.T, rho=s.rho, mu=s.mu, force=s.rho * s.U ** 2 * s.L,
                depth=1.0 / factor)


def wall_shear_from_fields(d, attrs, scales):
    """Wall shear stress (Pa) along the lower and upper walls of one fields file.

    ``u`` lives on the vertical faces x = (i + 1) hx at heights (j + 1/2) hy; the scheme
    holds no slip by a ghost value -u_0 behind each wall (the mean of the first face
    value and its ghost is zero), so its wall gradient is du/dy = 2 u_0 / hy, the wall
    flux of its own momentum balance (clot_petsc.fluid.traction).  That is second order
    for the scheme's fields: its steady channel flow is the parabola plus 1.5 hy^2 (so u
    is not 0 at the wall itself), which a one-sided difference through u = 0 at y = 0
    would read as a first-order error, 4 hy / 6 of the stress (5 % at 10 cells across).
    Both stresses are positive for flow in +x: tau_low = mu du/dy at y = 0,
    tau_up = -mu du/dy at y = ly.  In SI tau = mu_phys (U / L) (du*/dy*).

    Returns
    -------
    x_m, tau_low, tau_up : ndarray (nx,)
    """
    u = np.asarray(d["u"], dtype=float)
    ny, nx = u.shape
    hx, hy = attrs["lx"] / nx, attrs["ly"] / ny
    low = 2.0 * u[0] / hy
    up = 2.0 * u[-1] / hy
    k = scales["mu"] * scales["U"] / scales["L"]
    x = (np.arange(nx) + 1.0) * hx * scales["L"]
    return x, k * low, k * up


def _field_files(run_dir):
    files = sorted(glob.glob(str(Path(run_dir) / "fields_[0-9]*.h5")))
    final = Path(run_dir) / "fields_final.h5"
    if final.exists():
        files.append(str(final))
    return files


def wall_shear_stress(run_dir):
    """``wall_shear_stress.png`` and ``wall_shear_stress.csv`` from the saved fields.

    The figure: the stress along the lower wall (the clot's) and the upper wall at each
    saved step (darker = later; the last in black) with the clot's footprint shaded,
    and the time series of the largest and the mean stress on each wall.  The CSV: one
    row per saved step and wall position (step, t_s, x_mm, tau_lower_Pa, tau_upper_Pa).
    Needs no solver output beyond the fields files.
    """
    files = _field_files(run_dir)
    if not files:
        return None
    rows, series = [], []
    profiles = []
    scales = None
    for path in files:
        d, attrs = read_fields(path)
        if "u" not in d:
            continue
        scene = run_scene(run_dir, attrs)
        if scene is None:
            return None
        scales = scales or physical_scales(scene)
        x, lo, up = wall_shear_from_fields(d, attrs, scales)
        t_s = float(attrs["t"]) * scales["T"]
        step = int(attrs["step"])
        if profiles and profiles[-1][0] == step:   # fields_final repeats the last step
            continue
        profiles.append((step, t_s, x, lo, up))
        series.append((t_s, lo.max(), lo.mean(), up.max(), up.mean()))
        rows += [dict(step=step, t_s=t_s, x_mm=xi * 1e3, tau_lower_Pa=a, tau_upper_Pa=b)
                 for xi, a, b in zip(x, lo, up)]
    if not profiles:
        return None
    from .atomic import write_csv
    write_csv(Path(run_dir) / "wall_shear_stress.csv", rows)
    scene = run_scene(run_dir)
    fig, (a, b, c) = plt.subplots(3, 1, figsize=(8, 8.2))
    n = len(profiles)
    for k, (step, t_s, x, lo, up) in enumerate(profiles):
        last = k == n - 1
        col = "k" if last else plt.cm.viridis(0.15 + 0.7 * k / max(n - 1, 1))
        kw = dict(color=col, lw=1.4 if last else 0.7,
                  label=f"t = {t_s:.3g} s" if (last or k == 0) else None)
        a.plot(x * 1e3, lo, **kw)
        b.plot(x * 1e3, up, **kw)
    c_ = (scene or {}).get("clot", {})
    if c_.get("enabled"):
        L = scales["L"] * 1e3
        for cx in (c_.get("centers") or [c_.get("cx", 0.0)]):
            a.axvspan((cx - c_.get("a", 0.0)) * L, (cx + c_.get("a", 0.0)) * L,
                      color="r", alpha=0.12, lw=0, label="clot's base")
    for ax, wall in ((a, "lower wall (clot side)"), (b, "upper wall")):
        ax.set_xlabel("x along the vessel (mm)")
        ax.set_ylabel("wall shear stress (Pa)")
        ax.set_title(wall, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    S = np.array(series)
    c.plot(S[:, 0], S[:, 1], "C3.-", label="lower wall, max")
    c.plot(S[:, 0], S[:, 2], "C3:", label="lower wall, mean")
    c.plot(S[:, 0], S[:, 3], "C0.-", label="upper wall, max")
    c.plot(S[:, 0], S[:, 4], "C0:", label="upper wall, mean")
    c.set_xlabel("physical time (s)")
    c.set_ylabel("wall shear stress (Pa)")
    c.grid(alpha=0.3)
    c.legend(fontsize=7)
    return _save(fig, Path(run_dir) / "wall_shear_stress.png")


def adhesion_force(run_dir):
    """``adhesion.png``: the clot's load on the wall against physical time, in N per
    metre of depth (left axis) and in N for the depth the 2-D clot stands for (right
    axis), along and across the flow.

    Solid: the wall load (``wall_load_*``: anchors + the enclosed fluid's force on the
    feet + the kernel's wall share; docs/model.md, 'Adhesion and the enclosed fluid');
    thin: the anchors' share (``adhesion_*``); dashed: the load across a box around the
    clot (``transmitted_*``, a steady-state check of the wall load).  A run from before
    the wall load was written shows the anchors' force and the box's load only.
    """
    p = Path(run_dir) / "diagnostics.csv"
    scene = run_scene(run_dir)
    if not p.exists() or scene is None:
        return None
    d = _read_csv(p)
    if "adhesion_x" not in d:
        return None
    sc = physical_scales(scene)

    def newton(name):   # a column pair in N per m of depth (or made so)
        if f"{name}_x_N_per_m" in d:
            return d[f"{name}_x_N_per_m"], d[f"{name}_y_N_per_m"]
        return d[f"{name}_x"] * sc["force"], d[f"{name}_y"] * sc["force"]

    t = d["t_phys"]
    fig, a = plt.subplots(figsize=(7, 3.6))
    ax_, ay_ = newton("adhesion")
    wall = "wall_load_x" in d
    if wall:
        wx, wy = newton("wall_load")
        a.plot(t, wx, "C3", lw=1.2, label="F_x (along the flow), on the wall")
        a.plot(t, wy, "C0", lw=1.2, label="F_y (away from the wall), on the wall")
    a.plot(t, ax_, "C3", lw=0.6 if wall else 1.0, alpha=0.6 if wall else 1.0,
           label="F_x, the anchors' share" if wall else "F_x (along the flow), anchors")
    a.plot(t, ay_, "C0", lw=0.6 if wall else 1.0, alpha=0.6 if wall else 1.0,
           label="F_y, the anchors' share" if wall else "F_y (across), anchors")
    if "transmitted_x" in d:
        tx, ty = newton("transmitted")
        a.plot(t, tx, "C3--", lw=0.8, label="F_x, across a box around the clot (steady flow)")
        a.plot(t, ty, "C0--", lw=0.8, label="F_y, across a box around the clot (steady flow)")
    a.set_xlabel("physical time (s)")
    a.set_ylabel("force (N per m of depth)")
    a.grid(alpha=0.3)
    a.legend(fontsize=7)
    dep = sc["depth"]
    sec = a.secondary_yaxis("right", functions=(lambda f: f * dep * 1e6,
                                                lambda n: n / (dep * 1e6)))
    sec.set_ylabel(f"uN for a depth of {dep * 1e6:.3g} um")
    a.set_title("the clot's load on the wall (bold), its anchors' share (thin) and the "
                "load across a box around it (dashed)" if wall else
                "force on the clot's wall anchors", fontsize=9)
    return _save(fig, Path(run_dir) / "adhesion.png")


def clot_stress(run_dir):
    """``stress.png``: the clot's stress in Pa and its largest bond strain against
    physical time, from the ``stress_*_Pa`` and ``max_bond_strain`` columns of
    diagnostics.csv (docs/model.md, 'Stress in the clot'); the strain at which bonds
    snap is drawn dashed where the scene is readable."""
    p = Path(run_dir) / "diagnostics.csv"
    if not p.exists():
        return None
    d = _read_csv(p)
    if "stress_max_von_mises_Pa" not in d:
        return None
    t = d["t_phys"]
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5.6), sharex=True)
    a.plot(t, d["stress_max_von_mises_Pa"], "k", lw=1.0, label="von Mises, largest")
    a.plot(t, d["stress_mean_von_mises_Pa"], "C2", lw=1.2, label="von Mises of the mean")
    a.plot(t, d["stress_max_principal_Pa"], "C3", lw=0.8, label="principal, largest (tension)")
    a.plot(t, d["stress_min_principal_Pa"], "C0", lw=0.8,
           label="principal, smallest (compression)")
    a.axhline(0.0, color="0.6", lw=0.5)
    a.set_ylabel("stress in the clot (Pa)")
    a.grid(alpha=0.3)
    a.legend(fontsize=7)
    a.set_title("the clot on the wall: its triangles' extremes and its mean stress",
                fontsize=9)
    b.plot(t, d["max_bond_strain"], "C1", lw=1.0, label="largest bond strain l / L0 - 1")
    try:
        snap = float(run_scene(run_dir)["clot"]["snap_ratio"]) - 1.0
        b.axhline(snap, color="C3", ls="--", lw=0.8, label=f"bonds snap ({snap:g})")
    except Exception:   # a run folder without a readable scene: no threshold line
        pass
    b.set_xlabel("physical time (s)")
    b.set_ylabel("bond strain")
    b.grid(alpha=0.3)
    b.legend(fontsize=7)
    return _save(fig, Path(run_dir) / "stress.png")


def make_all(run_dir):
    """Every figure the run's files allow; returns the paths written."""
    made = [f(run_dir) for f in (snapshots, boundary_speed, bonds_emboli, obstacle,
                                 wall_shear_stress, adhesion_force, clot_stress)]
    return [m for m in made if m is not None]


def sweep_figures(out, rows):
    """Side-by-side final states (Re and then any other varied key such as the seed
    across, stiffness down) and the boundary-speed curves of every case of a sweep."""
    out = Path(out)
    # columns: Re, then whatever else varies (seed, amplitude, ...); rows: stiffness
    extra = [k for k in dict.fromkeys(k for r in rows for k in r)
             if (k in ("seed", "amplitude", "coupling") or "." in k)
             and len({str(r.get(k, "")) for r in rows}) > 1]

    def col(r):
        return (r["Re"],) + tuple(r.get(k, "") for k in extra)
    cols = sorted({col(r) for r in rows}, key=lambda t: tuple((str(type(v)), v) for v in t))
    facs = sorted({r["factor"] for r in rows if r["factor"] != ""}) or [""]
    w = 3.6 if len(cols) <= 6 else 2.4
    fig, axes = plt.subplots(len(facs), len(cols), figsize=(w * len(cols), 1.3 * len(facs) + 0.8),
                             squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for r in rows:
        ax = axes[facs.index(r["factor"]) if r["factor"] in facs else 0][cols.index(col(r))]
        f = out / r["case"] / "fields_final.h5"
        ax.set_title(f"Re {r['Re']:g}" + (f", factor {r['factor']:g}" if r["factor"] != ""
                                           else "")
                     + "".join(f", {k} {r.get(k, '')}" for k in extra), fontsize=8)
        if not f.exists():
            ax.text(0.5, 0.5, "stopped:\n" + r["stopped"][:60], ha="center", va="center",
                    fontsize=6, wrap=True, transform=ax.transAxes)
            continue
        d, a = read_fields(f)
        ax.imshow(np.hypot(d["u_cell"], d["v_cell"]), origin="lower",
                  extent=(0, a["lx"], 0, a["ly"]), cmap="viridis", aspect="equal")
        if "beads" in d:
            X, act = d["beads"], d["bead_active"].astype(bool)
            ax.plot(X[act, 0], X[act, 1], ".", color="r", ms=0.6)
    fig.tight_layout()
    _save(fig, out / "sweep_panels.png")
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for r in rows:
        p = out / r["case"] / "diagnostics.csv"
        if p.exists():
            d = _read_csv(p)
            ax.semilogy(d["t_phys"], d["mean_boundary_speed"], label=r["case"], lw=0.8)
    ax.set_xlabel("physical time (s)")
    ax.set_ylabel("mean boundary-bead speed")
    if ax.lines:
        ax.legend(fontsize=6)
    _save(fig, out / "sweep_speed.png")


def _edges(values, log):
    """Cell edges around sorted values: midpoints (geometric ones on a log axis)."""
    v = np.log10(values) if log else np.asarray(values, dtype=float)
    if len(v) == 1:
        half = 0.5 if log else 0.1 * abs(v[0]) or 0.5
        e = np.array([v[0] - half, v[0] + half])
    else:
        mid = 0.5 * (v[1:] + v[:-1])
        e = np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])
    return 10.0 ** e if log else e


def detachment_map(out, cells):
    """``detachment_map.png``: detachment probability and median time to the first
    embolus over Re (x) and stiffness factor (y, log), one row of two panels for every
    combination of the other varied keys (cells from :func:`clot_petsc.detachment.aggregate`).
    """
    from matplotlib.colors import LogNorm, Normalize
    out = Path(out)
    cells = [c for c in cells if c.get("factor", "") != ""]
    if not cells:
        return None
    axes_keys = ("Re", "factor")
    others = [k for k in cells[0] if (k in ("amplitude", "coupling") or "." in k)
              and len({c[k] for c in cells}) > 1]
    # the scene's name splits panels only where it is not given by Re and factor
    slots = {}
    for c in cells:
        slots.setdefault(tuple(c[k] for k in axes_keys + tuple(others)), set()).add(
            c.get("scene", ""))
    if any(len(v) > 1 for v in slots.values()):
        others = ["scene"] + others
    panels = {}
    for c in cells:
        panels.setdefault(tuple(c[k] for k in others), []).append(c)
    Res = sorted({float(c["Re"]) for c in cells})
    facs = sorted({float(c["factor"]) for c in cells})
    xe, ye = _edges(Res, False), _edges(facs, True)
    times = [float(c["median_first_embolus_s"]) for c in cells
             if c["median_first_embolus_s"] != ""]
    lo, hi = min(times, default=0.0), max(times, default=1.0)
    tnorm = LogNorm(lo, hi) if lo > 0 and hi > 10 * lo else Normalize(lo, hi)
    fig, axes = plt.subplots(len(panels), 2, figsize=(11, 3.6 * len(panels) + 0.4),
                             squeeze=False)
    for row, (key, cs) in zip(axes, sorted(panels.items(), key=lambda kv: str(kv[0]))):
        P = np.full((len(facs), len(Res)), np.nan)
        T = np.full_like(P, np.nan)
        label = {}
        for c in cs:
            j, i = facs.index(float(c["factor"])), Res.index(float(c["Re"]))
            if c["p_detach"] != "":
                P[j, i] = float(c["p_detach"])
            if c["median_first_embolus_s"] != "":
                T[j, i] = float(c["median_first_embolus_s"])
            known = c["runs"] - c["stopped"]
            label[j, i] = (f"{c['detached']}/{known}" if known else "no outcome") + \
                (f"\n({c['stopped']} stopped)" if c["stopped"] and known else "")
        tag = ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}"
                        for k, v in zip(others, key))
        for ax, Z, cmap, norm, what in (
                (row[0], P, "RdYlBu_r", Normalize(0, 1),
                 "detachment probability"),
                (row[1], T, "viridis", tnorm, "median time to first embolus (s)")):
            ax.set_facecolor("0.92")  # cells with nothing to show stay blank
            im = ax.pcolormesh(xe, ye, np.ma.masked_invalid(Z), cmap=cmap, norm=norm,
                               edgecolors="w", linewidth=0.5)
            ax.set_yscale("log")
            ax.set_xticks(Res, [f"{v:g}" for v in Res])
            ax.set_yticks(facs, [f"{v:g}" for v in facs])
            ax.minorticks_off()
            ax.set_xlim(xe[0], xe[-1])
            ax.set_ylim(ye[0], ye[-1])
            ax.set_xlabel("Re")
            ax.set_ylabel("stiffness factor")
            ax.set_title(what + (f" ({tag})" if tag else ""), fontsize=9)
            fig.colorbar(im, ax=ax)
        box = dict(boxstyle="round,pad=0.15", fc="w", alpha=0.7, lw=0)
        for (j, i), text in label.items():
            row[0].text(Res[i], facs[j], text, ha="center", va="center", fontsize=8, bbox=box)
            if np.isfinite(T[j, i]):
                row[1].text(Res[i], facs[j], f"{T[j, i]:.3g}", ha="center", va="center",
                            fontsize=8, bbox=box)
    fig.tight_layout()
    tmp = out / "detachment_map.png.tmp"
    fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    tmp.replace(out / "detachment_map.png")
    return out / "detachment_map.png"


def animation(run_dir, fps=4):
    """``clot.gif``: the clot over |u| through every saved field step (Pillow writer)."""
    from matplotlib.animation import FuncAnimation, PillowWriter
    data = []
    for p in _field_files(run_dir):          # the saved steps, then the final state
        d, a = read_fields(p)
        if not data or int(data[-1][1]["step"]) != int(a["step"]):
            data.append((d, a))
    if len(data) < 2:
        return None
    vmax = max(float(np.hypot(d["u_cell"], d["v_cell"]).max()) for d, _ in data) or 1.0
    d0, a0 = data[0]
    fig, ax = plt.subplots(figsize=(7, 1.9))
    im = ax.imshow(np.hypot(d0["u_cell"], d0["v_cell"]), origin="lower",
                   extent=(0, a0["lx"], 0, a0["ly"]), cmap="viridis", vmin=0, vmax=vmax)
    dots, = ax.plot([], [], ".", color="r", ms=1.0)
    rings, = ax.plot([], [], "o", mfc="none", mec="orange", ms=6, mew=1.2)   # emboli
    specks, = ax.plot([], [], "o", mfc="none", mec="0.75", ms=4, mew=0.8)    # debris
    min_area = _min_area(run_dir, a0)
    title = ax.set_title("")
    ax.set_xticks([])
    ax.set_yticks([])

    def frame(k):
        d, a = data[k]
        im.set_data(np.hypot(d["u_cell"], d["v_cell"]))
        if "beads" in d:
            X, act = d["beads"], d["bead_active"].astype(bool)
            dots.set_data(X[act, 0], X[act, 1])
            emb, deb = _free_beads(d, min_area)
            rings.set_data(X[emb, 0], X[emb, 1])
            specks.set_data(X[deb, 0], X[deb, 1])
        title.set_text(_time_label(run_dir, a))
        return im, dots, rings, specks, title
    anim = FuncAnimation(fig, frame, frames=len(data), blit=False)
    out = Path(run_dir) / "clot.gif"
    anim.save(out, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return out
