"""Why the Krylov marker solve needs tens of iterations, and what would cut them.

The implicit coupling solves (I + N C) U = z in marker space, N = J P J^T the projected
mobility (one projection per product), C = dt^2 K / (hx hy) the markers' stiffness
(src/clot_petsc/ib/implicit.py).  GMRES converges in few iterations where the spectrum
of the preconditioned operator A M^{-1}, A = I + N C, clusters near 1.  This builds N
densely (2 n probes) for the thesis clot in developed flow, step 3, and measures the
spectrum of A M^{-1} for candidate preconditioners M = I + N~ C:

* the Krylov mode's own, N~ = alpha J J^T (the unprojected local overlap);
* the exact N truncated to marker pairs closer than R (a local mobility), and tapered
  by a positive-definite Wendland function of radius R (keeps N~ positive definite);
* the Krylov preconditioner with the enclosed-area mode deflated (a coarse correction on
  C^{-1} times the uniform normal force on the boundary);
* N~ = J P_box J^T, the projection on a shorter channel of the same cells around the
  clot (box length lx_box): a mobility computed on a box a few times the clot's size.

Writes docs/benchmarks/marker_spectrum.md.

    .venv/bin/python bench/marker_spectrum.py          # 250x50, 100 boundary beads, ~1 min
"""
from __future__ import annotations

import argparse
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import provenance

ROOT = Path(__file__).resolve().parents[1]
SCENE = "thesis_re346_f1e5"


def make(lx, nx, ny, nb):
    from clot_petsc.scene import resolve
    from clot_petsc.simulation import Simulation
    ov = [f"domain.lx={lx}", f"domain.nx={nx}", f"domain.ny={ny}", "flow.inflow=poiseuille",
          f"clot.n_boundary={nb}", "clot.implicit_solver=krylov", "output.plots=false",
          "output.progress=0", "output.interval=0", "output.snapshots=[]"]
    return Simulation(resolve(SCENE, ov))


def wendland(r):
    """psi_{3,1}: compactly supported, positive definite in up to three dimensions."""
    r = np.clip(r, 0.0, 1.0)
    return (1 - r) ** 4 * (4 * r + 1)


def normal_mode(X):
    """The uniform outward normal force on the clot's boundary markers (bead-major)."""
    c = np.array([X[:, 0].mean(), 0.0])
    order = np.argsort(-np.arctan2(X[:, 1] - c[1], X[:, 0] - c[0]))
    P = X[order]
    t = np.gradient(P, axis=0)
    nrm = np.c_[t[:, 1], -t[:, 0]]
    nrm *= np.sign(np.einsum("ij,ij->i", nrm, P - c))[:, None]
    f = np.zeros_like(X)
    f[order] = nrm
    return f.ravel()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default="250x50")
    ap.add_argument("--n-boundary", type=int, default=100)
    ap.add_argument("--boxes", default="3.0,2.0,1.6", help="box channel lengths (L)")
    ap.add_argument("--radii", default="4,8,16,32,64", help="truncation radii (cells)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks" / "marker_spectrum.md"))
    a = ap.parse_args()
    nx, ny = (int(v) for v in a.grid.split("x"))
    lx = 5.0
    full = make(lx, nx, ny, a.n_boundary)
    for _ in range(3):
        full.step()
    ms = full.integrator.coupling("clot").marker_solve
    n2 = 2 * ms.n
    eye = np.eye(n2)
    N = ms._probe_columns(np.arange(n2), full.stepper)
    N = 0.5 * (N + N.T)
    C = ms.C if ms.C is not None else ms.c * ms._Ks.toarray()
    A = eye + N @ C
    X = ms.marker_positions.copy()
    h = full.grid.hx
    rows = []

    def spec(name, Minv):
        e = np.linalg.eigvals(A @ Minv)
        d = np.abs(e - 1.0)
        rows.append((name, float(np.abs(e).min()), float(np.abs(e).max()), float(d.max()),
                     int((d > 0.5).sum()), int((d > 0.1).sum())))
        print(rows[-1], flush=True)

    M_jj = np.column_stack([ms._precondition(eye[:, k])[0] for k in range(n2)])
    spec("alpha J J^T (the Krylov mode's)", M_jj)
    D = np.hypot(*(X[:, None, :] - X[None, :, :]).transpose(2, 0, 1))
    D2 = np.repeat(np.repeat(D, 2, 0), 2, 1)
    for R in (float(r) for r in a.radii.split(",")):
        spec(f"exact N truncated at {R:g} h", np.linalg.inv(eye + np.where(D2 < R * h, N, 0) @ C))
        spec(f"exact N tapered (Wendland) over {R:g} h",
             np.linalg.inv(eye + (N * wendland(D2 / (R * h))) @ C))
    Z = np.linalg.pinv(C) @ normal_mode(X)[:, None]
    Q = Z @ np.linalg.solve(Z.T @ A @ Z, Z.T)
    spec("alpha J J^T, enclosed-area mode deflated", M_jj @ (eye - A @ Q) + Q)
    for lb in (float(b) for b in a.boxes.split(",")):
        box = make(lb, int(round(lb * nx / lx)), ny, a.n_boundary)
        box.step()
        bs = box.integrator.coupling("clot").marker_solve
        bs.follow(X)                      # J at the full run's markers
        Nb = bs._probe_columns(np.arange(n2), box.stepper)
        Nb = 0.5 * (Nb + Nb.T)
        spec(f"J P_box J^T, a {lb:g} x 1 channel of the same cells "
             f"(|N - N_box| / |N| = {np.linalg.norm(N - Nb) / np.linalg.norm(N):.1e})",
             np.linalg.inv(eye + Nb @ C))
    L = ["# The marker solve's spectrum: what a preconditioner must capture", "",
         f"Made by `bench/marker_spectrum.py` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} "
         f"UTC, commit {provenance.commit()}: {SCENE} (developed flow, step 3) on "
         f"{a.grid}, clot.n_boundary = {a.n_boundary} ({ms.n} markers, the beads), "
         "the Krylov marker solve.  Eigenvalues lambda of the right-preconditioned "
         "operator (I + N C)(I + N~ C)^{-1}, N = J P J^T built densely by probes: GMRES "
         "needs few iterations where they cluster near 1.", "",
         "| preconditioner N~ | min abs(lambda) | max abs(lambda) | max abs(lambda - 1) "
         "| eigenvalues farther than 0.5 from 1 | farther than 0.1 |",
         "|---|---|---|---|---|---|"]
    for name, lo, hi, d, n5, n1 in rows:
        L.append(f"| {name} | {lo:.3g} | {hi:.3g} | {d:.3g} | {n5} of {n2} | {n1} |")
    L += ["", "A local approximation of the projected mobility, truncated or tapered, "
          "does no better than the unprojected overlap until its radius spans the clot: "
          "the projection's reach (the fluid's incompressibility) is what the "
          "preconditioner misses, and the enclosed-area mode is only its smallest "
          "eigenvalue.  The projection on a box a few times the clot's size captures it "
          "(the rows above): a lagged mobility built there, by probes on the box's small "
          "grid, is a candidate preconditioner whose cost does not grow with the channel."]
    Path(a.out).write_text("\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    main()
