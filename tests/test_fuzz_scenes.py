"""Property-based fuzzing of scene files and overrides against the one-line contract.

Bad input gets exactly one line on stderr and exit status 2, with no traceback and no
file written; good input checks with finite estimates.  The generator is
bench/fuzz_scenes.py's (the campaign of docs/benchmarks/fuzz_scenes.md runs many more
cases); hypothesis drives its random choices, derandomized so CI sees the same cases.
``check`` runs in this process (milliseconds a case); a few validating cases also run 2
steps in a subprocess, on 1 and on 2 ranks; and 300 cases run in-process on both ranks
of one ``mpiexec -n 2`` job (``check``, and ``run`` of those refused).
"""
import importlib.util
import random
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("fuzz_scenes", ROOT / "bench" / "fuzz_scenes.py")
fz = importlib.util.module_from_spec(_spec)
sys.modules["fuzz_scenes"] = fz
_spec.loader.exec_module(fz)

FUZZ = settings(max_examples=300, derandomize=True, deadline=None, database=None,
                suppress_health_check=list(HealthCheck))


@FUZZ
@given(rng=st.randoms(use_true_random=False), cls=st.sampled_from(fz.CLASSES))
def test_check_of_mutated_scene_keeps_the_contract(tmp_path_factory, rng, cls):
    case = fz.make_case(rng, cls)
    outcome, fails, _ = fz.check_case(case, tmp_path_factory.mktemp("case"))
    assert not fails, (case.cls, case.what, case.overrides, fails)
    assert outcome in ("ok", "refused")


def _validating_cases(tmp_path, count, seed=1):
    """The first ``count`` cases of a fixed random stream that pass `check` and are small
    enough to run, each of a different mutation class where possible."""
    rng, found, seen = random.Random(seed), [], set()
    for k in range(3000):
        cls = fz.CLASSES[k % len(fz.CLASSES)]
        if cls in seen and k < 1000:
            continue
        case = fz.make_case(rng, cls)
        folder = tmp_path / f"c{k}"
        outcome, fails, _ = fz.check_case(case, folder)
        assert not fails, (case.what, fails)
        if outcome == "ok" and fz.runnable(case, folder):
            found.append(case)
            seen.add(cls)
            if len(found) == count:
                break
    return found


def test_validating_mutated_scenes_run_two_steps(tmp_path):
    """A few validating cases: `run` 2 steps gives exit 0 and a finite summary (or a
    one-line refusal with nothing written; 'stopped' if the physics blows up)."""
    cases = _validating_cases(tmp_path, 4)
    assert len(cases) == 4
    for k, case in enumerate(cases):
        outcome, fails = fz.run_case(case, tmp_path / f"run{k}")
        assert not fails and outcome in ("ok", "refused", "stopped"), (case.what, fails)


@pytest.mark.mpi
def test_validating_and_bad_mutated_scenes_on_two_ranks(tmp_path):
    """On 2 ranks: a validating case runs; a refused one exits 2 with exactly one line on
    stderr (run/mpiexec silences OpenMPI's own banner), no traceback, nothing written."""
    good = _validating_cases(tmp_path, 1, seed=2)[0]
    outcome, fails = fz.run_case(good, tmp_path / "good", n=2)
    assert not fails and outcome in ("ok", "stopped"), (good.what, fails)
    for over in ("lysis.rate_per_s=inf", "scene.name=\"../..\""):
        bad = fz.Case("non_finite", "clot_quick",
                      (fz.SCENE_DIR / "clot_quick.toml").read_bytes(), overrides=[over])
        outcome, fails = fz.run_case(bad, tmp_path / f"bad{len(over)}", n=2)
        assert outcome == "refused" and not fails, (over, fails)


@pytest.mark.mpi
def test_mutated_scenes_keep_the_contract_on_two_ranks():
    """300 cases of the generator's seeded stream, each in-process on both ranks of one
    mpiexec -n 2 job (bench/fuzz_scenes.py --mpi-batch): ``check``, and ``run`` for the
    refused ones; alike on both ranks, rank 0 one line at most, rank 1 silent, no file
    and no results folder made."""
    from conftest import run_mpi
    p = run_mpi([ROOT / "bench" / "fuzz_scenes.py", "--mpi-batch", "300", "--seed", "7"],
                timeout=300)
    import json
    report = json.loads(p.stdout.strip().splitlines()[-1])
    assert report["n_failures"] == 0, report["failures"]
    assert report["outcomes"]["run refused"] > 150 and report["outcomes"]["check ok"] > 10
    assert not p.stderr.strip(), p.stderr[-2000:]
