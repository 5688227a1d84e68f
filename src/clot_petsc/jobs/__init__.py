"""HPC job scripts (Slurm, PBS) rendered from templates by ``python -m clot_petsc jobscript``."""
