#!/bin/bash
#PBS -N {job_name}
#PBS -l select=1:ncpus={ranks}:mpiprocs={ranks}
#PBS -l walltime={time}
#PBS -o {job_name}.log
#PBS -j oe
#PBS -r y
{extra_directives}
# PBS sends SIGTERM before killing a job at its limit or on qrerun: clot_petsc writes a
# checkpoint and exits; a rerun of this script continues from it.
set -euo pipefail
cd {workdir}
OUT={out}
if [ -f "$OUT/checkpoint.h5" ] && [ ! -f "$OUT/fields_final.h5" ]; then
  mpiexec -n {ranks} {python} -m clot_petsc run --restart "$OUT"
else
  mpiexec -n {ranks} {python} -m clot_petsc run {scene} {overrides} --out "$OUT"
fi
