#!/bin/bash
#PBS -N {job_name}
#PBS -l select=1:ncpus={ranks}:mpiprocs={ranks}
#PBS -l walltime={time}
#PBS -J 0-{last_case}
#PBS -j oe
#PBS -r y
{extra_directives}
# One array sub-job per case of the sweep; finished cases are skipped on resubmission.
# Afterwards: {python} -m clot_petsc sweep {scenes} {vary} {overrides} --out {out} --collect
# (--collect also writes the detachment map when Re, stiffness or seed vary.)  Without
# an array, one job of N ranks running `sweep ... --groups G` does G cases at a time
# on N/G ranks each and tabulates at the end.
set -euo pipefail
cd {workdir}
mpiexec -n {ranks} {python} -m clot_petsc sweep {scenes} {vary} {overrides} --out {out} \
    --case "$PBS_ARRAY_INDEX"
