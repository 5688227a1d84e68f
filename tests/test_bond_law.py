"""Kelvin-Voigt bond law: forces, signs, tension-only, snapping, Jacobian (MODEL.md sec. 3)."""
import numpy as np
import pytest

from clot_petsc import _bonds
from clot_petsc.clot import BondLaw, Network, semi_ellipse
from clot_petsc.errors import SceneError


def one_bond(xj=(3.0, 4.0), L0=4.0):
    """Bead 0 at the origin, bead 1 at xj, one bond of rest length L0."""
    X = np.array([[0.0, 0.0], xj])
    return Network(X, [1, 1], [[0, 1]], [L0], np.zeros((0, 3)), np.zeros((0, 3)))


def test_single_bond_formula():
    net = one_bond()                          # l = 5, unit vector (0.6, 0.8)
    law = BondLaw(net, kappa=2.0, eta=0.5, dt=0.1)
    F, T = law.forces(None, lprev=np.array([4.5]), return_tension=True)
    bracket = 2.0 * (5 - 4) + 0.5 * (5 - 4.5) / 0.1     # = 4.5
    assert T[0] == pytest.approx(bracket)
    np.testing.assert_allclose(F[0], bracket * np.array([0.6, 0.8]), rtol=1e-14)
    np.testing.assert_allclose(F[1], -F[0], rtol=1e-14)
    np.testing.assert_allclose(law.lengths(), [5.0])
    np.testing.assert_allclose(law.stretch(), [1.25])


def test_newtons_third_law_and_no_torque():
    net = semi_ellipse(0.0, 0.3, 0.2, n_boundary=20, n_interior=15, seed=3)
    rng = np.random.default_rng(0)
    X = net.X + 0.01 * rng.standard_normal(net.X.shape)
    law = BondLaw(net, kappa=1.3, eta=0.2, dt=1e-2)
    F = law.forces(X, lprev=net.L0 * 1.01)
    assert np.abs(F).max() > 1e-3
    np.testing.assert_allclose(F.sum(axis=0), 0.0, atol=1e-13)
    torque = X[:, 0] * F[:, 1] - X[:, 1] * F[:, 0]
    assert abs(torque.sum()) < 1e-13          # central forces


def test_dashpot_sign():
    net = one_bond(xj=(4.0, 0.0), L0=4.0)     # at rest length: only the dashpot acts
    law = BondLaw(net, kappa=1.0, eta=1.0, dt=0.1)
    lengthening = law.forces(None, lprev=np.array([3.9]))
    shortening = law.forces(None, lprev=np.array([4.1]))
    assert lengthening[0, 0] > 0              # pulls bead 0 towards bead 1 (resists)
    assert shortening[0, 0] < 0               # pushes them apart (resists)
    assert lengthening[0, 0] == pytest.approx(1.0 * 0.1 / 0.1)


def test_tension_only():
    net = one_bond(xj=(3.0, 0.0), L0=4.0)     # compressed spring, l = 3
    both = BondLaw(net, kappa=1.0, eta=0.0, dt=0.1)
    tens = BondLaw(net, kappa=1.0, eta=0.0, dt=0.1, tension_only=True)
    lp = np.array([3.0])
    assert both.forces(None, lp)[0, 0] == pytest.approx(-1.0)   # pushes apart
    np.testing.assert_array_equal(tens.forces(None, lp), 0.0)
    np.testing.assert_array_equal(tens.jacobian_blocks(None, lp), 0.0)
    # stretched but shortening fast: bracket 1*(5-4) + 1*(5-6)/0.1 = -9 < 0 -> no force
    net = one_bond(xj=(5.0, 0.0), L0=4.0)
    tens = BondLaw(net, kappa=1.0, eta=1.0, dt=0.1, tension_only=True)
    np.testing.assert_array_equal(tens.forces(None, np.array([6.0])), 0.0)
    # bracket > 0: identical to the law both ways
    both = BondLaw(net, kappa=1.0, eta=1.0, dt=0.1)
    np.testing.assert_array_equal(tens.forces(None, np.array([4.9])),
                                  both.forces(None, np.array([4.9])))


def test_snap_at_ratio_and_never_reform():
    X = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 2.99], [-3.2, 0.0]])
    net = Network(X, [2, 1, 1, 1], [[0, 1], [0, 2], [0, 3]], [1.0, 1.0, 1.0],
                  np.zeros((0, 3)), np.zeros((0, 3)))
    law = BondLaw(net, kappa=1.0, eta=0.0, dt=1.0, snap_ratio=3.0)
    snapped = law.snap()
    np.testing.assert_array_equal(snapped, [0, 2])         # l/L0 = 3.0 and 3.2 snap
    np.testing.assert_array_equal(net.alive, [False, True, False])
    assert law.snap().size == 0                              # nothing new
    net.X[1] = [0.5, 0.0]                                    # back to a short length
    assert law.snap().size == 0 and not net.alive[0]         # stays dead
    F = law.forces(None, lprev=net.lengths())
    np.testing.assert_allclose(F[1], 0.0)                    # dead bonds exert nothing
    assert F[2, 1] < 0                                       # the alive one still pulls


def test_jacobian_blocks_vs_finite_differences():
    net = semi_ellipse(0.0, 0.3, 0.2, n_boundary=16, n_interior=10, seed=1)
    rng = np.random.default_rng(2)
    X = net.X + 0.005 * rng.standard_normal(net.X.shape)
    lprev = net.L0 * (1 + 0.02 * rng.standard_normal(net.n_bonds))
    for tension_only in (False, True):
        law = BondLaw(net, kappa=1.7, eta=0.3, dt=0.05, tension_only=tension_only)
        K = law.jacobian_blocks(X, lprev)
        n = net.n_beads
        Jfull = np.zeros((2 * n, 2 * n))         # dF/dX assembled from the blocks
        for sign, (r, c) in zip((-1, 1, -1, 1), ((0, 0), (0, 1), (1, 1), (1, 0))):
            bi, bj = net.bonds[:, r], net.bonds[:, c]
            for a in range(2):
                for d in range(2):
                    np.add.at(Jfull, (2 * bi + a, 2 * bj + d), sign * K[:, a, d])
        h = 1e-7
        Jfd = np.empty_like(Jfull)
        for k in range(2 * n):                   # central differences, column by column
            E = np.zeros(2 * n)
            E[k] = h
            Fp = law.forces(X + E.reshape(n, 2), lprev).ravel()
            Fm = law.forces(X - E.reshape(n, 2), lprev).ravel()
            Jfd[:, k] = (Fp - Fm) / (2 * h)
        scale = np.abs(Jfull).max()
        assert np.abs(Jfull - Jfd).max() < 1e-6 * scale
        np.testing.assert_allclose(Jfull, Jfull.T, atol=1e-12 * scale)   # symmetric


def test_kernel_errors():
    net = one_bond(xj=(0.0, 0.0), L0=1.0)         # coincident beads: no direction
    law = BondLaw(net, kappa=1.0, eta=0.0, dt=1.0)
    with pytest.raises(ValueError, match="zero length"):
        law.forces(None, np.array([1.0]))
    with pytest.raises(IndexError):
        _bonds.bond_lengths(np.zeros((2, 2)), np.array([[0, 5]], dtype=np.int64),
                            np.empty(1))
    with pytest.raises(ValueError, match="lprev"):
        law.forces(None, np.ones(3))
    for bad in (dict(kappa=-1.0), dict(dt=0.0), dict(snap_ratio=1.0)):
        args = dict(kappa=1.0, eta=0.0, dt=1.0) | bad
        snap = args.pop("snap_ratio", 3.0)
        with pytest.raises(SceneError):
            BondLaw(net, snap_ratio=snap, **args)


@pytest.mark.parametrize("tension_only,scaled", [(False, False), (True, False), (False, True)])
def test_interior_residual_kernel_matches_bond_forces(tension_only, scaled):
    # the SNES residual (a C callable) equals -(scatter -> bond_forces -> gather), bit
    # for bit; with the snap-through drag; its checks
    net = semi_ellipse(0.0, 0.3, 0.2, n_boundary=20, n_interior=15, seed=3)
    rng = np.random.default_rng(1)
    free = np.flatnonzero(net.kind == 0)
    x = (net.X[free] + 0.01 * rng.standard_normal((len(free), 2))).ravel()
    lprev = net.L0 * rng.uniform(0.9, 1.1, net.n_bonds)
    scale = rng.uniform(0.5, 1.0, net.n_bonds) if scaled else None
    Xref = net.X.copy()
    Xref[free] = x.reshape(-1, 2)
    Fref = np.zeros_like(Xref)
    _bonds.bond_forces(Xref, net.bonds, net.L0, lprev, np.ones(net.n_bonds, np.uint8),
                       1.3, 0.2, 1e-2, tension_only, Fref, np.empty(net.n_bonds), scale)
    Xw, r = net.X.copy(), np.empty(x.size)
    res = _bonds.InteriorResidual(Xw, free, net.bonds, net.L0, 1.3, 0.2, 1e-2, tension_only)
    res.load(lprev, np.arange(net.n_bonds), scale)
    res.evaluate(x, r)
    assert np.abs(r).max() > 1e-3
    assert np.array_equal(r, -Fref[free].ravel())        # the residual is minus the force
    assert np.array_equal(Xw, Xref)
    res.set_drag(2.5, x - 0.1)                           # the snap-through's drag term
    res.evaluate(x, r)
    assert np.array_equal(r, -Fref[free].ravel() + 2.5 * (x - (x - 0.1)))
    with pytest.raises(ValueError, match="2 entries per free bead"):
        res.evaluate(x[:-2], r)
    with pytest.raises(ValueError, match="out of range"):
        res.load(lprev[:-1], np.arange(net.n_bonds), None)
    # SNES calls the same residual as a C function (attach): the same numbers
    from petsc4py import PETSc
    snes = PETSc.SNES().create(comm=PETSc.COMM_SELF)
    xv = PETSc.Vec().createWithArray(x.copy(), comm=PETSc.COMM_SELF)
    fv = xv.duplicate()
    res.attach(snes, fv)
    snes.computeFunction(xv, fv)
    assert np.array_equal(fv.getArray(), r) and res.failed_bond == -1
    # a zero-length bond: SNES's evaluation fails, and failed_bond names the bond
    i, j = net.bonds[0]
    if net.kind[i] == 0 and net.kind[j] == 0:
        bad = x.copy().reshape(-1, 2)
        bad[np.searchsorted(free, j)] = bad[np.searchsorted(free, i)]
        with pytest.raises(PETSc.Error):
            snes.computeFunction(PETSc.Vec().createWithArray(bad.ravel(),
                                                             comm=PETSc.COMM_SELF), fv)
        assert res.failed_bond == 0
    snes.destroy()


@pytest.mark.parametrize("tension_only,scaled", [(False, False), (True, False), (False, True)])
def test_network_diagnostics_kernel_matches_numpy(tension_only, scaled):
    # the per-step diagnostics pass against bond_forces and numpy lengths, with a dead
    # bond (it neither counts for the stretch nor pulls on an anchor)
    net = semi_ellipse(0.0, 0.3, 0.2, n_boundary=20, n_interior=15, seed=3)
    rng = np.random.default_rng(2)
    X = net.X + 0.01 * rng.standard_normal(net.X.shape)
    lprev = net.L0 * rng.uniform(0.9, 1.1, net.n_bonds)
    scale = rng.uniform(0.5, 1.0, net.n_bonds) if scaled else None
    anchor = (net.kind == 2).astype(np.uint8)
    alive = np.ones(net.n_bonds, np.uint8)
    dead = int(np.flatnonzero(anchor[net.bonds].any(axis=1))[0])
    alive[dead] = 0
    F = np.zeros_like(X)
    _bonds.bond_forces(X, net.bonds, net.L0, lprev, alive, 1.3, 0.2, 1e-2, tension_only, F,
                       np.empty(net.n_bonds), scale)
    L = np.linalg.norm(X[net.bonds[:, 1]] - X[net.bonds[:, 0]], axis=1)
    idx = np.flatnonzero(alive)
    touch = idx[anchor[net.bonds[idx]].any(axis=1)]
    edges = np.arange(0, net.n_bonds, 3)
    mv = np.flatnonzero(net.kind == 1)
    X0, Fm = X[mv] - 0.003 * rng.standard_normal((len(mv), 2)), rng.standard_normal((len(mv), 2))
    smax, emax, fx, fy, speed, gx, gy = _bonds.network_diagnostics(
        X, net.bonds, net.L0, lprev, idx, touch, anchor, edges, 1.3, 0.2, 1e-2,
        tension_only, scale, X0, np.ascontiguousarray(X[mv]), Fm)
    assert speed == pytest.approx(np.linalg.norm((X[mv] - X0) / 1e-2, axis=1).mean(),
                                  rel=1e-13)
    assert (gx, gy) == pytest.approx(tuple(Fm.sum(axis=0)), rel=1e-13, abs=1e-13)
    assert anchor.sum() > 0 and abs(fx) > 1e-6
    assert smax == (L / net.L0)[idx].max()
    assert emax == L[edges].max()
    assert (fx, fy) == pytest.approx(tuple(F[anchor > 0].sum(axis=0)), rel=1e-12, abs=1e-15)
    with pytest.raises(ValueError, match="out of range"):
        _bonds.network_diagnostics(X, net.bonds, net.L0, lprev, idx, touch, anchor,
                                   np.array([net.n_bonds]), 1.3, 0.2, 1e-2, tension_only,
                                   scale, X0, X0, Fm)
    with pytest.raises(ValueError, match="shapes"):
        _bonds.network_diagnostics(X, net.bonds, net.L0, lprev, idx, touch, anchor, edges,
                                   1.3, 0.2, 1e-2, tension_only, scale, X0, X0[1:], Fm)


@pytest.mark.parametrize("tension_only,scaled", [(False, False), (True, False), (False, True)])
def test_spring_forces_equal_forces_with_dashpots_at_rest(tension_only, scaled):
    # the implicit coupling's one-pass known force: forces(X, l) and lengths(X), bit for
    # bit, with a dead bond (its length still reported, no force)
    net = semi_ellipse(0.0, 0.3, 0.2, n_boundary=20, n_interior=15, seed=3)
    rng = np.random.default_rng(5)
    net.X[...] += 0.01 * rng.standard_normal(net.X.shape)
    net.alive[3] = False
    law = BondLaw(net, kappa=1.3, eta=0.2, dt=1e-2, tension_only=tension_only)
    if scaled:
        law.scale = rng.uniform(0.5, 1.0, net.n_bonds)
    F, l = law.spring_forces()
    assert np.array_equal(l, law.lengths())
    assert np.array_equal(F, law.forces(None, l))
    assert np.abs(F).max() > 1e-3
    net.X[net.bonds[5, 1]] = net.X[net.bonds[5, 0]]       # an alive bond of zero length
    with pytest.raises(ValueError, match="zero length"):
        law.spring_forces()


@pytest.mark.parametrize("tension_only,scaled", [(False, False), (True, False), (False, True)])
def test_snap_with_forces_equals_snap_then_spring_forces(tension_only, scaled):
    # the end of a step's one pass: the bonds snapped, then the next step's spring
    # forces and lengths at the same positions, bit for bit as the two calls in turn
    def make():
        net = semi_ellipse(0.0, 0.3, 0.2, n_boundary=20, n_interior=15, seed=3)
        rng = np.random.default_rng(5)
        net.X[...] += 0.01 * rng.standard_normal(net.X.shape)
        net.alive[3] = False
        law = BondLaw(net, kappa=1.3, eta=0.2, dt=1e-2, tension_only=tension_only,
                      snap_ratio=1.05)                     # some bonds are beyond it
        if scaled:
            law.scale = np.random.default_rng(6).uniform(0.5, 1.0, net.n_bonds)
        return net, law
    net, law = make()
    ref_snapped = law.snap()
    F_ref, l_ref = law.spring_forces()
    net2, law2 = make()
    out = (np.full((net2.n_beads, 2), np.nan), np.full(net2.n_bonds, np.nan))
    snapped, complete = law2.snap(forces_out=out)
    assert 0 < len(ref_snapped) < net.n_bonds // 2
    assert complete and np.array_equal(snapped, ref_snapped)
    assert np.array_equal(net2.alive, net.alive)
    assert np.array_equal(out[0], F_ref) and np.array_equal(out[1], l_ref)
    # an alive bond of zero length: the snap test as before, the forces not complete
    net3, law3 = make()
    b = next(k for k in range(net3.n_bonds) if net3.alive[k] and k not in ref_snapped
             and not np.isin(net3.bonds[k], net3.bonds[ref_snapped]).any())
    net3.X[net3.bonds[b, 1]] = net3.X[net3.bonds[b, 0]]
    net4, law4 = make()
    net4.X[...] = net3.X
    snapped, complete = law3.snap(forces_out=out)
    assert not complete and np.array_equal(snapped, law4.snap())
    with pytest.raises(ValueError, match=f"bond {b} has zero length"):
        law3.spring_forces()


def _staggered_lattice(d):
    """A triangulated unit square of spacing d (rows shifted by d/2)."""
    from clot_petsc.clot.network import from_points
    n = int(round(1 / d))
    g = np.linspace(0.0, 1.0, n + 1)
    X, Y = np.meshgrid(g, g)
    P = np.stack([X.ravel(), Y.ravel()], axis=1)
    P[:, 0] += 0.5 * d * (np.round(P[:, 1] / d) % 2) * (P[:, 0] < 1 - 1e-9)
    return from_points(P, np.zeros(len(P), dtype=int))


def test_the_mean_stretch_over_a_length_is_the_stretch_where_it_is_uniform():
    net = _staggered_lattice(1 / 8)
    law = BondLaw(net, kappa=1.0, eta=0.0, dt=1.0, snap_ratio=3.0, snap_length=0.3)
    X0 = net.X.copy()
    net.X[:] = 2.5 * X0                             # every bond at stretch 2.5
    np.testing.assert_allclose(law.mean_stretch(), 2.5, rtol=1e-12)
    assert law.snap().size == 0
    # a bond whose neighbours have all snapped is tested on its own stretch again
    net.alive[1:] = False
    net.X[:] = X0
    i, j = net.bonds[0]
    net.X[j] = X0[i] + 3.01 * (X0[j] - X0[i])
    assert law.mean_stretch()[0] == pytest.approx(3.01, rel=1e-12)
    np.testing.assert_array_equal(law.snap(), [0])
    with pytest.raises(SceneError, match="snap_length"):
        BondLaw(net, kappa=1.0, eta=0.0, dt=1.0, snap_length=-0.1)


def test_the_mean_stretch_converges_where_the_bond_stretch_is_singular():
    # a radial displacement c r^0.6 from a corner: strain ~ r^-0.4, singular there.  The
    # stretch of the bond at the corner grows without bound as the lattice is refined
    # (by 2^0.4 a halving); its mean over a fixed length converges
    local, mean = [], []
    for d in (1 / 8, 1 / 16, 1 / 32, 1 / 64):
        net = _staggered_lattice(d)
        law = BondLaw(net, kappa=1.0, eta=0.0, dt=1.0, snap_length=0.25)
        X0 = net.X.copy()
        r = np.hypot(X0[:, 0], X0[:, 1])
        u = 0.05 * np.power(r, 0.6 - 1.0, where=r > 0, out=np.zeros_like(r))[:, None] * X0
        net.X[:] = X0 + u
        lam = law.stretch()
        local.append(lam.max())
        mean.append(law.mean_stretch()[np.argmax(lam)])
    excess = np.array(local) - 1.0
    assert np.all(excess[1:] / excess[:-1] > 1.25)            # the local test diverges
    diff = np.abs(np.diff(mean))
    assert np.all(diff[1:] < 0.6 * diff[:-1])                 # the mean converges
    assert diff[-1] < 0.002 * mean[-1]


def test_a_scene_snap_length_reaches_the_bond_law_and_a_clot_breaks_later_with_it():
    # the mean over a length never exceeds the largest stretch within it, so with the
    # same motion up to the first snap, the averaged test snaps no earlier than the local
    from clot_petsc import scene as sc
    from clot_petsc.simulation import Simulation
    first = {}
    for ell in (0.0, 0.05):
        sim = Simulation(sc.resolve("clot_quick", [
            "domain.nx=50", "domain.ny=10", "clot.n_boundary=30", "time.dt=5e-3",
            "flow.inflow=poiseuille", "clot.stiffness_factor=1e-2",
            f"clot.snap_length={ell}"]))
        assert sim.clot.law.snap_length == ell
        for _ in range(200):
            sim.step()
        snaps = [e["step"] for e in sim.clot.events if e["event"] == "snap"]
        assert snaps                                   # the soft clot breaks either way
        first[ell] = snaps[0]
    assert first[0.05] > first[0.0]


def test_a_reference_length_scales_the_snap_ratio_to_the_same_fracture_energy():
    # three bonds of rest lengths 1, 1/4, 4 with reference length 1 and ratio 3: they
    # snap at 1 + 2 sqrt(1 / L0) = 3, 5, 2, i.e. at the same energy per unit length of
    # crack, kappa (lambda_c - 1)^2 L0 / 2 = 2 kappa
    L0 = np.array([1.0, 0.25, 4.0])
    X = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    net = Network(X, [2, 1, 1, 1], [[0, 1], [0, 2], [0, 3]], L0, np.zeros((0, 3)),
                  np.zeros((0, 3)))
    law = BondLaw(net, kappa=1.0, eta=0.0, dt=1.0, snap_ratio=3.0, snap_reference=1.0)
    np.testing.assert_allclose(law.snap_ratios, [3.0, 5.0, 2.0], rtol=1e-14)
    np.testing.assert_allclose((law.snap_ratios - 1) ** 2 * L0 / 2, 2.0, rtol=1e-14)
    # each just below its ratio: nothing snaps; each at it: all three
    for k, (direction, ratio) in enumerate(zip(([1, 0], [0, 1], [-1, 0]), (3.0, 5.0, 2.0))):
        net.X[k + 1] = np.array(direction) * L0[k] * ratio * (1 - 1e-9)
    assert law.snap().size == 0
    for k, (direction, ratio) in enumerate(zip(([1, 0], [0, 1], [-1, 0]), (3.0, 5.0, 2.0))):
        net.X[k + 1] = np.array(direction) * L0[k] * ratio
    np.testing.assert_array_equal(law.snap(), [0, 1, 2])
    # without a reference length the thesis's rule: one ratio for all
    assert np.all(BondLaw(net, kappa=1.0, eta=0.0, dt=1.0).snap_ratios == 3.0)
    with pytest.raises(SceneError, match="snap_reference"):
        BondLaw(net, kappa=1.0, eta=0.0, dt=1.0, snap_reference=-1.0)


def test_the_energy_scaled_snap_load_converges_at_a_crack_tip():
    # a crack tip's displacement c r^(1/2) (radial, from the corner): strain ~ r^(-1/2).
    # The load c at which the first bond snaps falls like L0^(1/2) under the thesis's
    # rule (lattices weaker the finer they are); with the snap ratio scaled by the rest
    # length to one fracture energy it converges (small strain: lambda - 1 ~ c)
    loads = {0.0: [], 1 / 16: []}
    for d in (1 / 8, 1 / 16, 1 / 32, 1 / 64):
        net = _staggered_lattice(d)
        X0 = net.X.copy()
        r = np.hypot(X0[:, 0], X0[:, 1])
        c = 1e-6
        u = c * np.power(r, 0.5 - 1.0, where=r > 0, out=np.zeros_like(r))[:, None] * X0
        net.X[:] = X0 + u
        for ref in loads:
            law = BondLaw(net, kappa=1.0, eta=0.0, dt=1.0, snap_ratio=1.5,
                          snap_reference=ref)
            excess = law.stretch() - 1.0
            loads[ref].append(c * np.min((law.snap_ratios - 1.0)[excess > 0]
                                         / excess[excess > 0]))
    local, energy = np.array(loads[0.0]), np.array(loads[1 / 16])
    np.testing.assert_allclose(local[1:] / local[:-1], 2 ** -0.5, rtol=0.05)
    np.testing.assert_allclose(energy, energy[0], rtol=1e-3)
