"""The assembled operators: consistency of projection, symmetry, and the fast solver."""
import numpy as np
import pytest
from petsc4py import PETSc

from clot_petsc.fluid import operators as ops
from clot_petsc.fluid.fastsolve import FastTransformPC
from clot_petsc.fluid.solvers import make_ksp
from clot_petsc.grid import MACGrid


def field_operator(grid, name):
    """The u and v Helmholtz operators (as the stepper builds them) and -Lap_p."""
    return {"u": lambda: ops.laplacian_u(grid, 1.0, -0.3, weighted=True),
            "v": lambda: ops.laplacian_v(grid, 1.0, -0.3, dummy_diag=1.0),
            "p": lambda: ops.neg_laplacian_p(grid)}[name]()


@pytest.fixture(params=[(5.0, 1.0, 40, 8), (2.0, 1.0, 12, 20)])
def grid(request):
    return MACGrid(*request.param)  # square and non-square cells


def test_pressure_operator_is_minus_div_grad(grid):
    """-Lap_p = D G exactly: the projection then leaves div u = 0 to solver tolerance."""
    Du, Dv = ops.divergence(grid)
    Gx, Gy = ops.gradient(grid)
    Lp = ops.assemble(grid, ops.neg_laplacian_p(grid))
    DG = Du.matMult(Gx)
    DG.axpy(1.0, Dv.matMult(Gy))
    DG.axpy(1.0, Lp)
    assert DG.norm() < 1e-12 * Lp.norm()


@pytest.mark.parametrize("name", ["u", "v", "p"])
def test_operators_symmetric(grid, name):
    A = ops.assemble(grid, field_operator(grid, name))
    At = A.transpose(PETSc.Mat())
    At.axpy(-1.0, A)
    assert At.norm() < 1e-13 * A.norm()


def test_laplacian_exact_on_quadratics():
    """Lap of a quadratic in y is exact with the wall closures up to the wall terms."""
    g = MACGrid(1.0, 1.0, 6, 10)
    L = ops.assemble(g, ops.laplacian_v(g))
    v = g.create_vec()
    # v = y (1 - y) vanishes on both walls (nodes): interior Lap = -2 exactly
    g.set_from_function(v, "v", lambda X, Y: Y * (1 - Y))
    out = g.create_vec()
    L.mult(v, out)
    a = g.owned_array(out)[:-1, 1:-1]  # away from the x-closures (v odd there)
    assert np.allclose(a, -2.0, atol=1e-10)


@pytest.mark.parametrize("name", ["u", "v", "p"])
def test_fast_transform_inverts_assembled_operator(grid, name):
    op = field_operator(grid, name)
    A = ops.assemble(grid, op)
    ksp = make_ksp(grid, A, op, f"test{name}_", "fft")
    b, x, r = grid.create_vec(), grid.create_vec(), grid.create_vec()
    rng = np.random.default_rng(1)
    grid.owned_array(b)[...] = rng.standard_normal(grid.owned.shape)
    ksp.solve(b, x)
    A.mult(x, r)
    r.axpy(-1.0, b)
    assert r.norm() < 1e-11 * b.norm()
    ksp.destroy()


def test_fast_transform_refuses_split_in_y():
    g = MACGrid(1.0, 1.0, 8, 8, comm=PETSc.COMM_SELF, proc_sizes=(1, 1))
    op = ops.neg_laplacian_p(g)
    op.ybc = ("N_cell", "D_cell")
    with pytest.raises(ValueError, match="no fast transform"):
        FastTransformPC(g, op)
