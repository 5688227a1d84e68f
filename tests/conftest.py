"""Shared helpers: running a script under mpiexec with the project's launcher."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_mpi(args, n=2, timeout=300, cwd=None, check=True):
    """Run ``python ARGS`` on ``n`` ranks through run/mpiexec; return CompletedProcess."""
    cmd = [str(ROOT / "run" / "mpiexec"), "-n", str(n), sys.executable] + [str(a) for a in args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                          cwd=cwd or ROOT, env=dict(os.environ))
    if check and proc.returncode != 0:
        raise AssertionError(f"mpiexec failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


def run_cli(args, n=None, timeout=300, cwd=None):
    """Run ``python -m clot_petsc ARGS`` serially (n=None) or on n ranks."""
    if n is None:
        return subprocess.run([sys.executable, "-m", "clot_petsc"] + [str(a) for a in args],
                              capture_output=True, text=True, timeout=timeout, cwd=cwd or ROOT)
    return run_mpi(["-m", "clot_petsc"] + list(args), n=n, timeout=timeout, cwd=cwd, check=False)


def stopped_run_continues(args, tmp_path, stop_after, n=None):
    """Run the CLI's ``run`` ARGS whole, and again stopped after step ``stop_after`` (a
    SIGTERM through --stop-after) and restarted from its checkpoint, serially (n=None)
    or on n ranks: the two must end the same bit for bit (test_restart.same_results)."""
    import signal
    from test_restart import same_results
    full, part = tmp_path / "full", tmp_path / "part"
    p = run_cli(args + ["--out", full], n=n)
    assert p.returncode == 0, p.stderr
    p = run_cli(args + ["--out", part, "--stop-after", str(stop_after)], n=n)
    assert p.returncode == 128 + signal.SIGTERM, p.stderr
    p = run_cli(["run", "--restart", part, "--quiet"], n=n)
    assert p.returncode == 0, p.stderr
    same_results(full, part)


def restart_continues(scene, overrides, tmp_path, steps=8, restored=None):
    """Run ``scene`` with ``overrides`` for ``steps`` steps, checkpoint it, restore it
    into a new Simulation (``restored(sim)``: checks on it before it goes on) and run
    ``steps`` more: the beads and the velocity must equal those of an uninterrupted run
    bit for bit."""
    import numpy as np
    from clot_petsc import scene as sc
    from clot_petsc.simulation import Simulation
    part = Simulation(sc.resolve(scene, overrides))
    full = Simulation(sc.resolve(scene, overrides))
    for _ in range(steps):
        part.step()
    for _ in range(2 * steps):
        full.step()
    part.save_checkpoint(tmp_path)
    again = Simulation(sc.resolve(scene, overrides))
    again.restore(tmp_path / "checkpoint.h5")
    if restored is not None:
        restored(again)
    for _ in range(steps):
        again.step()
    assert np.array_equal(again.clot.net.X, full.clot.net.X)
    assert np.array_equal(again.stepper.u.getArray(), full.stepper.u.getArray())


@pytest.fixture
def mpi():
    return run_mpi



def same_on_one_and_two_ranks(tmp_path, args):
    """Run ``python -m clot_petsc ARGS`` on 1 and on 2 ranks; check that the final beads,
    bonds and fields agree (beads to 1e-11, velocities to 1e-9 and pressure to 1e-8 of
    their size); return the two
    fields_final.h5 files as dicts of arrays for further checks."""
    import h5py
    import numpy as np
    p1 = run_cli(list(args) + ["--out", tmp_path / "one"])
    p2 = run_cli(list(args) + ["--out", tmp_path / "two"], n=2)
    assert p1.returncode == 0 and p2.returncode == 0, p1.stderr + p2.stderr
    out = []
    for name in ("one", "two"):
        with h5py.File(tmp_path / name / "fields_final.h5") as f:
            out.append({k: f[k][...] for k in f if isinstance(f[k], h5py.Dataset)})
    a, b = out
    assert np.allclose(a["beads"], b["beads"], rtol=0, atol=1e-11)
    assert np.array_equal(a["bond_alive"], b["bond_alive"])
    # (p to 1e-8: a clot's force corrections carry its interior's equilibrium, solved to
    # the SNES's absolute tolerance, into the force and the pressure increments)
    for k, tol in (("u", 1e-9), ("v", 1e-9), ("p", 1e-8)):
        assert np.allclose(a[k], b[k], rtol=0, atol=tol * np.abs(a[k]).max()), k
    return a, b


@pytest.fixture(autouse=True)
def _restore_logging():
    """Leave the package's logger as each test found it: the command line, called in the
    test process, routes it to stderr and stops its propagation (caplog needs it)."""
    import logging
    log = logging.getLogger("clot_petsc")
    saved = (list(log.handlers), log.level, log.propagate)
    yield
    log.handlers[:], log.level, log.propagate = saved[0], saved[1], saved[2]
