"""The trade table's soft-clot rows: each run against the converged network's finest grid."""
import pytest

from clot_petsc.bench.trade import clot_network_trade, clot_trade


def run(grid, h, nb, snap, half, ranks=1, wall=1.0, **kw):
    r = dict(grid=grid, h=h, n_boundary=nb, scheme="chorin", dt=1e-3, spacing=0.5,
             per_edge=4, marker_length=0.002, ranks=ranks, wall_s=wall,
             first_snap=dict(t=snap), first_embolus=None, half_shed=dict(t=half))
    r.update(kw)
    return r


def test_rows_are_errors_against_the_finest_grid_of_the_chosen_network():
    runs = {k: r for k, r in enumerate([
        run("250x50", 0.02, 25, 3.4, 10.0, wall=2.0),
        run("500x100", 0.01, 25, 3.5, 10.4, wall=5.0),
        run("1000x200", 0.005, 25, 3.5, 10.5, ranks=2),          # the reference
        run("250x50", 0.02, 100, 3.1, 9.0),                      # another network
        run("250x50", 0.02, 25, 9.9, 99.0, seed=3),              # another interior
        run("250x50", 0.02, 25, 9.9, 99.0, snap_length=0.03),    # another rupture rule
    ])}
    rows = clot_trade(runs)
    got = {(r["setting"].split(",")[0], r["quantity"].split(" of the ")[1].split()[0]):
           (r["error"], r["wall_s"]) for r in rows}
    assert set(got) == {(g, q) for g in ("250x50", "500x100")
                        for q in ("first-snap", "half-shed")}
    assert got[("250x50", "first-snap")] == (pytest.approx(0.1 / 3.5), 2.0)
    assert got[("500x100", "half-shed")] == (pytest.approx(0.1 / 10.5), 5.0)
    assert all("against 1000x200" in r["quantity"] for r in rows)
    # the thesis's 100-bead network is there too when asked for, against its own finest
    assert clot_trade(runs, n_boundary=100) == []     # (a single grid: no reference pair)


def test_network_rows_are_means_over_interiors_against_the_finest_network():
    runs = {k: r for k, r in enumerate(
        [run("500x100", 0.01, 50, 3.0 + 0.1 * s, 9.0 + s, seed=s, wall=1.0 + s)
         for s in range(3)]
        + [run("500x100", 0.01, 100, 3.2, 10.0 + s, seed=s, wall=4.0) for s in range(3)]
        + [run("500x100", 0.01, 200, 3.3, 12.0, seed=s) for s in range(2)]   # 2 < 3
        + [run("500x100", 0.01, 50, 9.9, 99.0, seed=9, snap_length=0.03),    # another rule
           run("1000x200", 0.005, 50, 9.9, 99.0, seed=9)])}                  # another grid
    rows = clot_network_trade(runs)
    assert len(rows) == 2               # n_boundary 50 against 100, first snap and half shed
    snap, half = sorted(rows, key=lambda r: r["quantity"])
    assert "first-snap" in snap["quantity"] and "against n_boundary 100" in snap["quantity"]
    assert snap["error"] == pytest.approx(abs(3.1 - 3.2) / 3.2)
    assert half["error"] == pytest.approx(abs(10.0 - 11.0) / 11.0) and half["wall_s"] == 2.0
    assert "3 interiors; one interior's sd 10.0%" in half["setting"]
    assert clot_network_trade(runs, min_interiors=4) == []
