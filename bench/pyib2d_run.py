"""Time pyIB2d's Turek-Hron example per step, on a grid of one's choice.

Runs under pyIB2d's own Python (its virtual environment: numpy, scipy, matplotlib,
numba, pyfftw), never clot_petsc's; ``bench/pyib2d_compare.py`` calls it as

    VENV/bin/python bench/pyib2d_run.py --worker '{"ib2d": ".../pyIB2d", "nx": 256,
        "ny": 64, "steps": 10}'

and reads the line ``RESULT {json}`` it prints.  The example is copied into a temporary
folder and its ``input2d`` changed there only: the grid (Nx, Ny), the domain's height
(Ly = Lx Ny / Nx, so that cells stay square as IB2d's delta kernel assumes; the
structure, made for the example's Ly = 0.25, sits in the lower part of the periodic
box), the end time (the given steps and one more at the example's dt) and no output
beyond the set-up's.  A step is timed from one call of the fluid solve
(``please_Update_Fluid_Velocity``, once a step) to the next: the whole loop of the
step -- Lagrangian forces, spreading, the FFT fluid solve, interpolation and the move.
"""
import json
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path


def _edit_input2d(text, nx, ny, steps):
    """The example's input2d with the grid, height, end time and output changed."""
    def value(name):
        return float(re.search(rf"^\s*{name}\s*=\s*([-+.\deE]+)", text, re.M).group(1))

    def put(t, name, v):
        return re.sub(rf"^(\s*{name}\s*=\s*)[-+.\deE]+", rf"\g<1>{v}", t, flags=re.M)
    lx, dt = value("Lx"), value("dt")
    for name, v in (("Nx", nx), ("Ny", ny), ("Ly", repr(lx * ny / nx)),
                    ("Tfinal", repr((steps + 1.5) * dt)), ("print_dump", 10 ** 9)):
        text = put(text, name, v)
    for flag in re.findall(r"^\s*(save_\w+|plot_\w+)\s*=", text, re.M):
        text = put(text, flag, 0)
    return text


def worker(spec):
    ib2d = Path(spec["ib2d"]).resolve()
    example = ib2d / "Examples" / "Turek_Hron"
    work = Path(tempfile.mkdtemp(prefix="pyib2d_"))
    try:
        for f in example.iterdir():
            if f.is_file():
                shutil.copy(f, work / f.name)
        inp = work / "input2d"
        inp.write_text(_edit_input2d(inp.read_text(), spec["nx"], spec["ny"],
                                     spec["steps"]))
        markers = int((work / "channel.vertex").read_text().split()[0])
        sys.path[:0] = [str(work), str(ib2d / "IBM_Blackbox")]
        import os
        os.chdir(work)
        import IBM_Driver as driver
        from please_Initialize_Simulation import please_Initialize_Simulation
        stamps = []
        solve = driver.please_Update_Fluid_Velocity

        def timed(*args, **kwargs):
            stamps.append(time.perf_counter())
            return solve(*args, **kwargs)
        driver.please_Update_Fluid_Velocity = timed
        t0 = time.perf_counter()
        params = please_Initialize_Simulation()
        driver.main(*params)
        t1 = time.perf_counter()
        stamps.append(t1)            # (the end of the last step)
        steps = sorted(b - a for a, b in zip(stamps[1:], stamps[2:]))
        print("RESULT " + json.dumps(dict(
            markers=markers, steps=len(steps), setup_s=stamps[0] - t0,
            first_step_s=stamps[1] - stamps[0],
            ms_per_step=1e3 * steps[len(steps) // 2] if steps else None)), flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] != "--worker":
        raise SystemExit("usage: pyib2d_run.py --worker SPEC (JSON); see the docstring")
    worker(json.loads(sys.argv[2]))
