"""Capture the step a stepping run fails on, and replay it alone: for working on the iteration.

python benchmarks/stepping_replay.py capture N STEPS FILE   # the deposited footing of stepping_footing_scale.py
python benchmarks/stepping_replay.py replay FILE [MAX_ITER]

``capture`` runs the footing of ``stepping_footing_scale.py`` (N deposited disks, STEPS footing steps)
and pickles, each time a step fails, the step system and the arguments of that step (the last
failure overwrites the file: when the run stops it holds the step it stopped on). ``replay``
loads it and solves that step again with the current code (optionally with another ``max_iter``),
printing JSON: converged or why not, solves, seconds. A 500-disk capture replays in under a second,
where reaching it takes the whole run.  The pickle holds the code's own objects: capture and
replay with the same version.
"""

import json
import pickle
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def capture(n: int, steps: int, path: str) -> None:
    import packings

    import grainpolar as gp
    from grainpolar.generate import deposited_disks
    from grainpolar.laws import ContactLaw
    from grainpolar.stepping import iteration as it
    from grainpolar.stepping import solve_steps

    width = 1.2 * np.sqrt(n)
    p = deposited_disks(n, width, seed=1)
    c = gp.detect_contacts(p, 0.01)
    step = it.StepSystem.step

    def kept(self, start, f_ext, cm, uc, guess=None):
        try:
            return step(self, start, f_ext, cm, uc, guess)
        except it.StepFailed:
            # factors do not pickle: dropped, refactored on replay (the kept ordering too: found again)
            held = self.solver.prepared, self.solver.cycle, self.solver.lu
            self.solver.prepared = self.solver.cycle = self.solver.lu = None
            try:
                with open(path, "wb") as fh:
                    pickle.dump((self, start, f_ext, cm, uc, guess), fh)
            finally:
                self.solver.prepared, self.solver.cycle, self.solver.lu = held
            raise

    it.StepSystem.step = kept
    stages = packings.footing_stages(width, steps)
    warnings.simplefilter("ignore")
    t0 = time.perf_counter()
    res = solve_steps(p, c, ContactLaw(gp.Springs(1e5, 4e4, 1e3), tension=False, friction=0.5, rolling=0.1), stages,
                      rtol=1e-8)
    print(json.dumps({"seconds": round(time.perf_counter() - t0, 1), "stopped": res.stopped, "file": path}))


def replay(path: str, max_iter: int | None) -> None:
    from grainpolar.stepping import iteration as it

    with open(path, "rb") as fh:
        system, start, f_ext, cm, uc, guess = pickle.load(fh)
    if max_iter is not None:
        system.max_iter = max_iter
    t0 = time.perf_counter()
    try:
        done = system.step(start, f_ext, cm, uc, guess)
        out = {"converged": True, "solves": done.iterations, "residual": done.residual}
    except it.StepFailed as exc:
        out = {"converged": False, "why": str(exc)}
    out["seconds"] = round(time.perf_counter() - t0, 2)
    print(json.dumps(out))


if __name__ == "__main__":
    if sys.argv[1] == "capture":
        capture(int(sys.argv[2]), int(sys.argv[3]), sys.argv[4])
    else:
        replay(sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else None)
