"""Figures of a run, remade from its saved results alone (``plot RUN_DIR``).

* ``snapshots.png``: the clot (beads, intact bonds) over the velocity magnitude at every
  saved field step (the thesis's snapshot steps where reached);
* ``boundary_speed.png``: mean speed of the boundary beads against step and against
  physical time (thesis Figs 4.1, 4.14, 4.23, 4.24);
* ``bonds_emboli.png``: bonds intact and emboli against physical time;
* ``obstacle.png``: drag and lift of a tethered obstacle.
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
    """Side-by-side final states (Re across, stiffness down, where they vary) and the
    boundary-speed curves of every case of a sweep."""
    out = Path(out)
    Res = sorted({r["Re"] for r in rows})
    facs = sorted({r["factor"] for r in rows if r["factor"] != ""}) or [""]
    fig, axes = plt.subplots(len(facs), len(Res), figsize=(3.6 * len(Res), 1.3 * len(facs) + 0.8),
                             squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for r in rows:
        ax = axes[facs.index(r["factor"]) if r["factor"] in facs else 0][Res.index(r["Re"])]
        f = out / r["case"] / "fields_final.h5"
        ax.set_title(f"Re {r['Re']:g}" + (f", factor {r['factor']:g}" if r["factor"] != ""
                                           else ""), fontsize=8)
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
