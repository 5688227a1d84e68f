"""Render the job-script templates of this folder (``jobscript`` verb)."""
from __future__ import annotations

import re
import shlex
import sys
from pathlib import Path

from ..errors import SceneError

HERE = Path(__file__).parent
SCHEDULERS = ("slurm", "pbs")


def render(scheduler, ranks, time, out, scene=None, overrides=(), sweep=None, vary=(),
           job_name="clot_petsc", workdir=".", python=None, directives=()):
    """The text of a job script.

    Parameters
    ----------
    scheduler : {'slurm', 'pbs'}
    ranks : int
    time : str
        Wall-clock limit, HH:MM:SS.
    out : str
        Results folder (one run) or sweep folder.
    scene : str, optional
        The scene of a single run.
    sweep : list of str, optional
        Scenes/patterns of a sweep (then a job array, one task per case).
    """
    if scheduler not in SCHEDULERS:
        raise SceneError(f"jobscript: unknown scheduler {scheduler!r}; allowed: slurm, pbs")
    if not (isinstance(ranks, int) and ranks >= 1):
        raise SceneError(f"jobscript: --ranks must be an integer >= 1, got {ranks!r}")
    if not re.fullmatch(r"\d+:\d\d:\d\d", time):
        raise SceneError(f"jobscript: --time {time!r}: expected HH:MM:SS")
    q = shlex.quote
    fields = dict(job_name=q(job_name), ranks=ranks, time=time, out=q(str(out)),
                  workdir=q(str(workdir)), python=q(python or sys.executable),
                  overrides=" ".join(q(o) for o in overrides),
                  extra_directives="\n".join(directives))
    if sweep:
        from ..sweep import cases
        n = len(cases(sweep, vary, overrides))  # validates every case now
        fields.update(scenes=" ".join(q(s) for s in sweep), last_case=n - 1,
                      vary=" ".join(f"--vary {q(v)}" for v in vary))
        template = HERE / f"{scheduler}_sweep.sh"
    else:
        from .. import scene as sc
        sc.resolve(scene, list(overrides))  # a bad scene fails here, not in the queue
        fields.update(scene=q(scene))
        template = HERE / f"{scheduler}_run.sh"
    return template.read_text().format(**fields)
