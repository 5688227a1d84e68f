"""The mobility's tables read by two ranks, each its share of the blocks of target faces:
the same N as one rank's reading of all of them, and the same bits on both ranks.

Run as ``run/mpiexec -n 2 python tests/mpi/mobility_ranks_check.py``
(tests/test_ib_parallel.py does).  Markers near the bottom wall and the inflow of a
channel, sparse rows of J drawn from the same seed on both ranks, blocks made small
(``mobility.BLOCK``) so that each family pair has several; N must agree with one rank's
to 1e-14 of its largest entry and be identical on both ranks, and so must the same N
kept in the markers' faces (``BoxMobility.faces``); any failure makes every
rank exit with status 1.
"""
import numpy as np
import scipy.sparse as sp

from clot_petsc.ib import mobility

import two_ranks   # (tests/mpi: the scripts' common frame)


def rows(rng, X, nx, ny):
    """Sparse J-like rows (n, nx ny): positive weights on the 4 x 4 faces about X."""
    r, c, v = [], [], []
    for m, (x, y) in enumerate(X):
        for i in range(int(x) - 1, int(x) + 3):
            for j in range(int(y) - 1, int(y) + 3):
                if 0 <= i < nx and 0 <= j < ny:
                    r.append(m)
                    c.append(j * nx + i)
                    v.append(rng.random())
    return sp.csr_matrix((v, (r, c)), shape=(len(X), nx * ny))


def checks(comm, log):
    nx, ny, n = 120, 24, 40
    rng = np.random.default_rng(7)
    X = np.c_[rng.uniform(2, 40, n), rng.uniform(0.5, 10, n)]
    Ju, Jv = rows(rng, X, nx, ny), rows(rng, X, nx, ny)
    mobility.BLOCK = 2000
    box = mobility.BoxMobility(nx, ny, 1.0 / ny, 1.0 / ny)
    one = box.matrix(Ju, Jv)
    two = box.matrix(Ju, Jv, comm=comm)
    fails = 0
    err = np.abs(two - one).max() / np.abs(one).max()
    if not err <= 1e-14:
        log(f"N read by two ranks differs from one rank's by {err:.2e}")
        fails += 1
    other = comm.sendrecv(two, dest=1 - comm.rank, source=1 - comm.rank)
    if not np.array_equal(other, two):
        log("the two ranks hold different N")
        fails += 1
    # the same N kept in the markers' faces (J_S P_S J_S^T), read by two ranks
    face = box.faces(Ju, Jv, comm=comm)
    err = np.abs(face.toarray() - one).max() / np.abs(one).max()
    if not err <= 1e-14:
        log(f"N kept in its faces, read by two ranks, differs from one rank's N by "
            f"{err:.2e}")
        fails += 1
    other = comm.sendrecv(face.PS, dest=1 - comm.rank, source=1 - comm.rank)
    if not np.array_equal(other, face.PS):
        log("the two ranks hold different P_S")
        fails += 1
    return fails


if __name__ == "__main__":
    two_ranks.run("mobility_ranks_check", checks)
