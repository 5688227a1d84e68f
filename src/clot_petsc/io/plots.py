"""Figures of a run, remade from its saved results alone (``plot RUN_DIR``).

* ``snapshots.png``: the clot (beads, intact bonds) over the velocity magnitude at every
  saved field step (the thesis's snapshot steps where reached);
* ``boundary_speed.png``: mean speed of the boundary beads against step and against
  physical time (thesis Figs 4.1, 4.14, 4.23, 4.24);
* ``bonds_emboli.png``: bonds intact and emboli against physical time;
* ``obstacle.png``: drag and lift of a tethered obstacle.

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
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]} if rows else {}


def snapshots(run_dir, out=None):
    files = sorted(glob.glob(str(Path(run_dir) / "fields_[0-9]*.h5")))
    final = Path(run_dir) / "fields_final.h5"
    if final.exists():
        files.append(str(final))
    if not files:
        return None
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
        ax.set_title(f"step {int(attrs['step'])}, t = {attrs['t']:.3g}", fontsize=9)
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
    b.step(d["t_phys"], d["emboli"] + d["emboli_exited"], "C3", where="post")
    b.set_ylabel("emboli (formed)", color="C3")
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


def make_all(run_dir):
    """Every figure the run's files allow; returns the paths written."""
    made = [f(run_dir) for f in (snapshots, boundary_speed, bonds_emboli, obstacle)]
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
    files = sorted(glob.glob(str(Path(run_dir) / "fields_[0-9]*.h5")))
    if len(files) < 2:
        return None
    data = [read_fields(p) for p in files]
    vmax = max(float(np.hypot(d["u_cell"], d["v_cell"]).max()) for d, _ in data) or 1.0
    d0, a0 = data[0]
    fig, ax = plt.subplots(figsize=(7, 1.9))
    im = ax.imshow(np.hypot(d0["u_cell"], d0["v_cell"]), origin="lower",
                   extent=(0, a0["lx"], 0, a0["ly"]), cmap="viridis", vmin=0, vmax=vmax)
    dots, = ax.plot([], [], ".", color="r", ms=1.0)
    title = ax.set_title("")
    ax.set_xticks([])
    ax.set_yticks([])

    def frame(k):
        d, a = data[k]
        im.set_data(np.hypot(d["u_cell"], d["v_cell"]))
        if "beads" in d:
            X, act = d["beads"], d["bead_active"].astype(bool)
            dots.set_data(X[act, 0], X[act, 1])
        title.set_text(f"step {int(a['step'])}, t = {a['t']:.3g}")
        return im, dots, title
    anim = FuncAnimation(fig, frame, frames=len(data), blit=False)
    out = Path(run_dir) / "clot.gif"
    anim.save(out, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return out
