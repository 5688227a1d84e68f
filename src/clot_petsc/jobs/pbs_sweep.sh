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
set -euo pipefail
cd {workdir}
mpiexec -n {ranks} {python} -m clot_petsc sweep {scenes} {vary} {overrides} --out {out} \
    --case "$PBS_ARRAY_INDEX"
