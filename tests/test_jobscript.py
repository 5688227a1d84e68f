"""Job scripts: valid bash, the right ranks, and restart-on-requeue that works."""
import os
import subprocess

import pytest

from conftest import ROOT, run_cli


@pytest.mark.parametrize("scheduler", ["slurm", "pbs"])
@pytest.mark.parametrize("sweep", [False, True])
def test_rendered_scripts_are_valid_bash_with_ranks(tmp_path, scheduler, sweep):
    args = ["jobscript", "--scheduler", scheduler, "--ranks", "16", "--time", "04:00:00",
            "--out", tmp_path / "o"]
    args += (["--sweep", "thesis_*", "--vary", "clot.seed=0,1,2"] if sweep
             else ["thesis_re346_f1e5", "time.steps=20000"])
    p = run_cli(args)
    assert p.returncode == 0, p.stderr
    script = tmp_path / "job.sh"
    script.write_text(p.stdout)
    assert subprocess.run(["bash", "-n", str(script)]).returncode == 0
    text = p.stdout
    if scheduler == "slurm":
        assert "#SBATCH --ntasks=16" in text and "#SBATCH --time=04:00:00" in text
        assert "--signal=TERM@120" in text and "--requeue" in text
    else:
        assert "ncpus=16:mpiprocs=16" in text and "mpiexec -n 16" in text
    if sweep:  # 8 scenes x 3 seeds = 24 array tasks
        assert ("#SBATCH --array=0-23" in text) or ("#PBS -J 0-23" in text)
    else:
        assert "run --restart" in text and "time.steps=20000" in text


def test_bad_jobscript_arguments():
    p = run_cli(["jobscript", "--scheduler", "lsf", "--ranks", "2", "--time", "1:00:00",
                 "--out", "x", "clot_quick"])
    assert p.returncode == 2 and "unknown scheduler" in p.stderr
    p = run_cli(["jobscript", "--scheduler", "slurm", "--ranks", "2", "--time", "90min",
                 "--out", "x", "clot_quick"])
    assert p.returncode == 2 and "HH:MM:SS" in p.stderr
    p = run_cli(["jobscript", "--scheduler", "slurm", "--ranks", "2", "--time", "1:00:00",
                 "--out", "x", "clot_quick", "flow.Re=-3"])
    assert p.returncode == 2 and "flow.Re" in p.stderr


@pytest.mark.mpi
def test_slurm_script_runs_and_continues_after_requeue(tmp_path):
    """Run the rendered script with a stand-in srun (mpiexec -n 2): first a requeued job
    that finds a checkpoint and continues it, then the same run from scratch; equal."""
    out = tmp_path / "job"
    p = run_cli(["jobscript", "--scheduler", "slurm", "--ranks", "2", "--time", "00:10:00",
                 "--out", out, "--workdir", ROOT, "clot_quick", "time.steps=30",
                 "output.plots=false"])
    script = tmp_path / "job.sh"
    script.write_text(p.stdout)
    bindir = tmp_path / "bin"
    bindir.mkdir()
    (bindir / "srun").write_text(f"#!/bin/bash\nexec {ROOT / 'run' / 'mpiexec'} -n 2 \"$@\"\n")
    (bindir / "srun").chmod(0o755)
    env = dict(os.environ, PATH=f"{bindir}:{os.environ['PATH']}")
    # a first attempt that was stopped (as by the scheduler's SIGTERM) after 11 steps
    # (on the job's 2 ranks: a requeued job continues bit for bit on the same rank count;
    # across rank counts results agree to solver tolerance only)
    p = run_cli(["run", "clot_quick", "time.steps=30", "output.plots=false", "--out", out,
                 "--stop-after", "11", "--quiet"], n=2)
    assert p.returncode == 143 and (out / "checkpoint.h5").exists()
    p = subprocess.run(["bash", str(script)], env=env, capture_output=True, text=True,
                       cwd=tmp_path, timeout=300)
    assert p.returncode == 0, p.stderr
    assert '"restarted_from": 11' in (out / "summary.json").read_text()
    fresh = tmp_path / "fresh"
    p = run_cli(["run", "clot_quick", "time.steps=30", "output.plots=false", "--out", fresh,
                 "--quiet"], n=2)
    assert p.returncode == 0
    assert (out / "diagnostics.csv").read_text() == (fresh / "diagnostics.csv").read_text()
