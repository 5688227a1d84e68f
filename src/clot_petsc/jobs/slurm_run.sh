#!/bin/bash
#SBATCH --job-name={job_name}
#SBATCH --ntasks={ranks}
#SBATCH --time={time}
#SBATCH --output={job_name}-%j.log
#SBATCH --requeue
# SIGTERM to the job step 120 s before the time limit: clot_petsc finishes its step,
# writes a checkpoint and exits; on requeue the run continues from it.
#SBATCH --signal=TERM@120
{extra_directives}
set -euo pipefail
cd {workdir}
OUT={out}
if [ -f "$OUT/checkpoint.h5" ] && [ ! -f "$OUT/fields_final.h5" ]; then
  srun {python} -m clot_petsc run --restart "$OUT"
else
  srun {python} -m clot_petsc run {scene} {overrides} --out "$OUT"
fi
