"""The ``pfmg`` solver family: CG + one hypre PFMG V-cycle on a structured copy.

The structured copy must be the AIJ operator of record, the V-cycle a symmetric positive
map (CG needs it), the solves must match the exact fast-transform solve, and a flow run
must be as accurate as with ``fft``, on 1 and 2 ranks (both process splits).
"""
import numpy as np
import pytest
from petsc4py import PETSc

from clot_petsc import scene as sc
from clot_petsc.errors import SceneError
from clot_petsc.fluid import operators as ops
from clot_petsc.fluid import pfmg
from clot_petsc.fluid.inflow import make_inflow
from clot_petsc.fluid.solvers import FAMILIES, make_ksp
from clot_petsc.fluid.stepper import Stepper
from clot_petsc.grid import MACGrid
from conftest import ROOT, run_mpi

NU_DT = 0.01  # velocity operators I - nu dt Lap, stiff enough that the solve is not trivial


def grid():
    return MACGrid(5.0, 1.0, 60, 14, comm=PETSc.COMM_SELF)


def operators(g):
    """The stepper's three operators: u (weighted outflow row), v (dummy row), p."""
    return {"u": ops.laplacian_u(g, 1.0, -NU_DT, weighted=True),
            "v": ops.laplacian_v(g, 1.0, -NU_DT, dummy_diag=1.0),
            "p": ops.neg_laplacian_p(g)}


def random_vec(g, seed):
    x = g.create_vec()
    g.owned_array(x)[...] = np.random.default_rng(seed).standard_normal(g.owned.shape)
    g.modified(x)
    return x


@pytest.mark.parametrize("field", ["u", "v", "p"])
def test_structured_copy_is_the_symmetric_aij_operator(field):
    g = grid()
    op = operators(g)[field]
    A = ops.assemble(g, op)
    assert A.isSymmetric(1e-12)
    s = pfmg.StructuredOperator(g, op)
    x, y = random_vec(g, 1), g.create_vec()
    A.mult(x, y)
    x3, y3 = s.create_vec(), s.create_vec()
    x3.getArray()[:] = x.getArray(readonly=True)
    s.mat.mult(x3, y3)
    assert np.abs(y3.getArray() - y.getArray()).max() <= 1e-13 * np.abs(y.getArray()).max()
    s.destroy()


@pytest.mark.parametrize("field", ["u", "v", "p"])
def test_pfmg_v_cycle_is_symmetric_positive(field):
    g = grid()
    op = operators(g)[field]
    ksp = make_ksp(g, ops.assemble(g, op), op, "pressure_", "pfmg")
    pc = ksp.getPC()
    x, y = random_vec(g, 2), random_vec(g, 3)
    px, py = g.create_vec(), g.create_vec()
    pc.apply(x, px)
    pc.apply(y, py)
    assert abs(y.dot(px) - x.dot(py)) <= 1e-12 * px.norm() * y.norm()
    assert x.dot(px) > 0


@pytest.mark.parametrize("field", ["u", "v", "p"])
def test_pfmg_solve_matches_exact_fft_solve(field):
    g = grid()
    op = operators(g)[field]
    A = ops.assemble(g, op)
    b = random_vec(g, 4)
    rtol = 1e-10
    sol = {}
    for family in ("fft", "pfmg"):
        ksp = make_ksp(g, A, op, "pressure_", family, rtol=rtol)
        x = g.create_vec()
        ksp.solve(b, x)
        assert ksp.getConvergedReason() > 0
        sol[family] = x
    assert ksp.getIterationNumber() < 30  # multigrid: a handful of CG iterations
    # the requested tolerance is on the true residual ...
    r = g.create_vec()
    A.mult(sol["pfmg"], r)
    r.axpy(-1.0, b)
    assert r.norm() <= rtol * b.norm() * (1 + 1e-6)
    # ... and the solution is the exact one to that tolerance times the conditioning
    d = sol["pfmg"].copy()
    d.axpy(-1.0, sol["fft"])
    assert d.norm() <= 1e-7 * sol["fft"].norm()


def test_defaults_do_not_leak_and_the_command_line_wins():
    g = grid()
    op = operators(g)["p"]
    A = ops.assemble(g, op)
    opts = PETSc.Options()
    before = opts.getAll()
    ksp = make_ksp(g, A, op, "pressure_", "pfmg")
    assert opts.getAll() == before  # the programmatic defaults were for that KSP only
    b, x = random_vec(g, 5), g.create_vec()
    ksp.solve(b, x)
    its_default = ksp.getIterationNumber()
    opts["pressure_pc_pfmg_relax_type"] = "jacobi"  # hypre's plain Jacobi: a poor smoother
    try:
        ksp2 = make_ksp(g, A, op, "pressure_", "pfmg")
        x.set(0.0)
        ksp2.solve(b, x)
        assert ksp2.getIterationNumber() > 3 * its_default
    finally:
        opts.delValue("pressure_pc_pfmg_relax_type")


def startup_poiseuille(solver, ny=16, nx=8, dt=1e-3, T=0.2, Re=1.0):
    g = MACGrid(1.0, 1.0, nx, ny, comm=PETSc.COMM_SELF)
    exact = make_inflow("startup_poiseuille", Re, 1.0)
    st = Stepper(g, Re, dt, exact, scheme="ab2cn", pressure_solver=solver,
                 velocity_solver=solver, rtol=1e-12)
    for _ in range(int(round(T / dt))):
        st.step()
    u = g.owned_array(st.u).copy()
    return u, np.abs(u - exact(st.t, g.coords("u")[1])).max()


def test_startup_poiseuille_with_pfmg_as_accurate_as_fft():
    u_fft, err_fft = startup_poiseuille("fft")
    u_pfmg, err_pfmg = startup_poiseuille("pfmg")
    assert err_fft < 1e-2  # the space error at ny = 16 (second order, tests/test_channel_flow.py)
    assert abs(err_pfmg - err_fft) <= 1e-6 * err_fft, (err_pfmg, err_fft)
    assert np.abs(u_pfmg - u_fft).max() < 1e-9


@pytest.mark.mpi
def test_pfmg_two_ranks_equal_one_rank():
    proc = run_mpi([ROOT / "tests" / "mpi" / "pfmg_ranks_check.py"], n=2, timeout=300)
    assert "OK" in proc.stdout, proc.stdout


def test_pfmg_impossible_is_a_one_line_scene_error(monkeypatch):
    g = grid()
    # all-Neumann Laplacian: constants are its null space, CG + PFMG cannot solve it
    op = ops.Operator2D(g.nx, g.ny, g.hx, g.hy, ("N_cell", "N_cell"), ("N_cell", "N_cell"),
                        0.0, -1.0, -1.0)
    with pytest.raises(SceneError, match=r"solver: 'pfmg' is not possible here: .*singular"
                       ) as exc:
        make_ksp(g, ops.assemble(g, op), op, "pressure_", "pfmg")
    assert "\n" not in str(exc.value)
    monkeypatch.setattr(pfmg, "_has_hypre", lambda: False)
    op = operators(g)["p"]
    with pytest.raises(SceneError, match="without hypre") as exc:
        make_ksp(g, ops.assemble(g, op), op, "pressure_", "pfmg")
    assert "\n" not in str(exc.value)


def test_scene_accepts_pfmg():
    assert "pfmg" in FAMILIES
    s = sc.resolve(None, ["solver.pressure=pfmg", "solver.velocity=pfmg"])
    assert (s["solver"]["pressure"], s["solver"]["velocity"]) == ("pfmg", "pfmg")
    with pytest.raises(SceneError, match="'pfmg'"):
        sc.resolve(None, ["solver.pressure=pfmgg"])
