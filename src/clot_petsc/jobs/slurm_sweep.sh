#!/bin/bash
#SBATCH --job-name={job_name}
#SBATCH --ntasks={ranks}
#SBATCH --time={time}
#SBATCH --array=0-{last_case}
#SBATCH --output={job_name}-%A_%a.log
#SBATCH --requeue
#SBATCH --signal=TERM@120
{extra_directives}
# One array task per case of the sweep; finished cases are skipped on resubmission.
# Afterwards: {python} -m clot_petsc sweep {scenes} {vary} {overrides} --out {out} --collect
# (--collect also writes the detachment map when Re, stiffness or seed vary.)  Without
# an array, one job of N ranks running `sweep ... --groups G` does G cases at a time
# on N/G ranks each and tabulates at the end.
set -euo pipefail
cd {workdir}
srun {python} -m clot_petsc sweep {scenes} {vary} {overrides} --out {out} \
    --case "$SLURM_ARRAY_TASK_ID"
