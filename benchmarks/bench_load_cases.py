"""Benchmark: several load cases on one DEM system cost one solver setup.

``solve_dem_cases`` factors (CHOLMOD) or builds the AMG hierarchy once; the
first case's ``solve_info.seconds`` includes that setup, the later cases' only
their solve with the kept factor or hierarchy.  This script times it on a
random packing and prints one JSON document::

    python benchmarks/bench_load_cases.py            # 2e4 disks
    python benchmarks/bench_load_cases.py --n 1500   # the unit test's size

For each solver: the first case's and the later cases' solve seconds (median of
``--repeat`` runs) and their ratio.  The exit status is 1 when a later case is not
faster than the first (the factor or hierarchy was redone), else 0.  The tests
check the setup count (tests/unit/test_load_cases.py); the timing lives here
because wall times on a shared machine are no test.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import warnings

from grainpolar import PointLoad, PressureLoad, Springs, Support, detect_contacts, solve_dem_cases
from grainpolar.dem import RattlerWarning
from grainpolar.generate import random_disks


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20_000, help="disks (default 20000)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per solver (default 3)")
    ap.add_argument("--solvers", nargs="+", default=["cholmod", "amg"])
    args = ap.parse_args(argv)

    side = (args.n * 1.0) ** 0.5  # about one disk of radius 0.4-0.6 per unit area
    P = random_disks(args.n, (0, 0, side, side), seed=7)
    C = detect_contacts(P, 0.05)
    springs = Springs(1000.0, 400.0, 50.0)
    supports = [Support({"ux": 0.0, "uy": 0.0}, side="bottom")]
    cases = [
        [PressureLoad("top", 10.0, 0.1 * side, 0.4 * side)],
        [PressureLoad("top", 4.0, 0.5 * side, 0.8 * side)],
        [PointLoad([10, 20], {"fy": -1.0})],
    ]
    out = {"n_particles": P.n, "n_contacts": C.n, "solvers": {}}
    ok = True
    for solver in args.solvers:
        first, later = [], []
        for _ in range(args.repeat):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RattlerWarning)
                results = solve_dem_cases(P, C, springs, supports, cases, solver=solver)
            first.append(results[0].solve_info.seconds)
            later.extend(r.solve_info.seconds for r in results[1:])
        f, s = statistics.median(first), statistics.median(later)
        out["solvers"][solver] = {"first_case_s": f, "later_case_s": s, "first_over_later": f / s if s else None,
                                  "method": results[0].solve_info.method}
        ok &= max(later) < f
    out["later_cases_faster"] = bool(ok)
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
