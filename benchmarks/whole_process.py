"""`grainpolar run` timed as a user times it: a fresh process, wall clock and peak memory, median of 3.

For each size a packing file and a case file (the strip-load problem of
``packings.py``) are written first (not timed); then ``grainpolar run case.toml
--no-report -q`` runs ``--repeats`` times in fresh processes (wall time and the
child's peak resident memory from ``wait4``), beside the in-process stage times
of its ``summary.json``; ``--report`` runs add the default command (with the
report) at the sizes given.  The growth exponent is the slope of log(time)
against log(N) between sizes; the memory-bandwidth bound of CG is the CG
iterations times the matrix's bytes over the machine's streaming bandwidth
(measured here by numpy copies, one core), for the solve and for CG alone
(the solve less the solver's setup).  Side by side in the same run
(``--compare``): at 2D 1e5 the scipy SuperLU code a user would write on the
same problem (``run.py``'s baseline: COO -> CSR, free-DOF slicing, ``spsolve``;
its time leaves out reading and contact detection), at 2D 1e6 PARDISO and
pyamg (smoothed aggregation + CG, the same rigid-body modes and rtol) on the
same matrix, each with its setup and one solve.

Usage::

    python benchmarks/whole_process.py                          # 2D 1e4-1e6, 3D 1e4-1e6, median of 3
    python benchmarks/whole_process.py --repeats-million 1      # one run of the two 1e6 sizes
    python benchmarks/whole_process.py --sizes 2:1e4 2:1e5 2:1e6 3:1e4 3:1e5 3:1e6:1   # 3D 1e6 once
    python benchmarks/whole_process.py --sizes 2:1e4 3:1e4 --repeats 1 --out /tmp/wp.json   # a smoke test
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import packings  # noqa: E402

DEFAULT_SIZES = ["2:1e4", "2:1e5", "2:1e6", "3:1e4", "3:1e5", "3:1e6"]


def write_case(folder: Path, dim: int, n: int) -> dict:
    """The packing file and a case file for the strip-load problem; returns the packing's counts."""
    from grainpolar.io.csv import write_csv

    p = packings.packing(dim, n)
    write_csv(folder / "packing.csv", p)
    e = p.extent
    w = e[dim] - e[0]
    fixed = "ux = 0.0\nuy = 0.0\n" + ("uz = 0.0\n" if dim == 3 else "")
    sides = [("bottom", fixed), ("left", "ux = 0.0\n"), ("right", "ux = 0.0\n")]
    if dim == 3:
        sides += [("back", "uz = 0.0\n"), ("front", "uz = 0.0\n")]
    s = packings.springs(dim)
    text = (f'[packing]\nfile = "packing.csv"\ncontact_tolerance = 0.01\n\n[springs]\nkn = {s.kn}\nks = {s.ks}\n'
            f"gt = {s.gt}\n")
    text += "".join(f'\n[[support]]\nside = "{side}"\n{dofs}' for side, dofs in sides)
    text += (f'\n[[load]]\nkind = "pressure"\nside = "top"\nvalue = 10.0\nfrom = {e[0] + 0.4 * w}\n'
             f'to = {e[0] + 0.6 * w}\n\n[solve]\nmethods = ["dem"]\n')
    (folder / "case.toml").write_text(text)
    return {"particles": p.n, "dim": dim}


#: Runs a command and prints its exit code, wall time and peak memory: a small process of its own, so
#: that the child's peak is not inflated by the pages it shares with a large parent until it execs.
_TIMER = ("import json, resource, subprocess, sys, time; t = time.perf_counter(); "
          "p = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE); "
          "w = time.perf_counter() - t; m = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024; "
          "print(json.dumps([p.returncode, w, m, p.stderr.decode()[-2000:]]))")


def timed(command: list, cwd: Path) -> tuple[float, int]:
    """Wall time [s] and peak resident memory [bytes] of a command run in a fresh process."""
    out = subprocess.run([sys.executable, "-c", _TIMER, *map(str, command)], cwd=cwd, capture_output=True,
                         text=True, check=True)
    code, wall, rss, err = json.loads(out.stdout)
    if code:
        raise RuntimeError(f"{' '.join(map(str, command))} failed: {err}")
    return wall, rss


def streaming_bandwidth(n_bytes: int = 1 << 30, repeats: int = 5) -> float:
    """Best of ``repeats`` numpy copies of ``n_bytes`` [bytes/s], counting the read and the write."""
    a = np.ones(n_bytes // 8)
    b = np.empty_like(a)
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        np.copyto(b, a)
        best = min(best, time.perf_counter() - t0)
    return 2 * a.nbytes / best


def matrix_bytes(dim: int, n_particles: int, n_contacts: int) -> int:
    """Bytes of the BSR stiffness: ``N + 2C`` blocks of ``b x b`` float64 and one int32 index each."""
    b = 3 if dim == 2 else 6
    return (n_particles + 2 * n_contacts) * (b * b * 8 + 4)


def run_size(dim: int, n: int, repeats: int, report_repeats: int, tmp: Path) -> dict:
    folder = tmp / f"d{dim}_{n}"
    folder.mkdir()
    row = write_case(folder, dim, n) | {"n_target": n}
    exe = [sys.executable, "-c", "import sys; from grainpolar.cli import main; sys.exit(main())"]
    runs = []
    for k in range(repeats):
        wall, rss = timed([*exe, "run", "case.toml", "--out", f"out{k}", "--no-report", "-q"], folder)
        summary = json.loads((folder / f"out{k}" / "summary.json").read_text())
        runs.append({"wall_s": wall, "peak_rss_gb": rss / 1e9, "in_process": summary["seconds"],
                     "dem_timings": summary["results"]["dem"]["timings"]})
    summary = json.loads((folder / "out0" / "summary.json").read_text())
    dem = summary["results"]["dem"]
    row.update(contacts=summary["n_contacts"], dofs=dem["dofs"], solver=dem["solver"], iterations=dem["iterations"],
               wall_s=statistics.median(r["wall_s"] for r in runs),
               peak_rss_gb=statistics.median(r["peak_rss_gb"] for r in runs), runs=runs)
    if report_repeats:
        with_report = [timed([*exe, "run", "case.toml", "--out", f"report{k}", "-q"], folder)
                       for k in range(report_repeats)]
        row["with_report_wall_s"] = statistics.median(w for w, _ in with_report)
        row["with_report_peak_rss_gb"] = statistics.median(r for _, r in with_report) / 1e9
    return row


def superlu_script(dim: int, n: int) -> dict:
    """The scipy SuperLU code a user would write on the same problem (``run.py``'s baseline), in its own process."""
    out = subprocess.run([sys.executable, str(HERE / "run.py"), "--baseline", json.dumps({"dim": dim, "n": n})],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


_OTHER_SOLVERS = """
import json, sys, time
import numpy as np
sys.path.insert(0, sys.argv[1])
from solver_crossover import _system
from grainpolar import solvers
K, B, f = _system(int(sys.argv[2]), int(sys.argv[3]))
rows = {"dofs": K.shape[0]}
def timed(name, make):
    t = time.perf_counter(); x, its = make()(f); s = time.perf_counter() - t
    rows[name] = {"seconds": s, "iterations": its, "relres": float(np.linalg.norm(K @ x - f) / np.linalg.norm(f))}
    print(json.dumps({name: rows[name]}), file=sys.stderr, flush=True)
timed("grainpolar_amg", lambda: solvers._SOLVERS["amg"](K, B, 1e-8))
def pyamg_cg():
    import pyamg
    ml = pyamg.smoothed_aggregation_solver(K.tobsr(), B=B)  # its defaults, as a user would call it
    def apply(rhs):
        res = []
        x = ml.solve(rhs, tol=1e-8, accel="cg", residuals=res)
        return x, len(res) - 1
    return apply
timed("pyamg", pyamg_cg)
if "pardiso" in solvers.available_solvers():
    timed("pardiso", lambda: solvers._SOLVERS["pardiso"](K.tocsr(), B, 1e-8))
print(json.dumps(rows))
"""


def other_solvers(dim: int, n: int) -> dict:
    """PARDISO, pyamg (smoothed aggregation + CG) and the project's AMG on the same matrix, setup + one solve."""
    out = subprocess.run([sys.executable, "-c", _OTHER_SOLVERS, str(HERE), str(dim), str(n)], capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="+", default=DEFAULT_SIZES, help="DIM:N[:REPEATS]")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--repeats-million", type=int, default=3, help="runs of the sizes of 1e6 and more")
    ap.add_argument("--report", nargs="*", default=["2:1e5", "2:1e6"], help="sizes also run with the report")
    ap.add_argument("--compare", nargs="*", default=["2:1e5", "2:1e6"],
                    help="sizes compared with the other codes: the scipy SuperLU script below 1e6, "
                         "PARDISO and pyamg on the same matrix from 1e6")
    ap.add_argument("--out", default=str(HERE / "results_whole_process.json"))
    args = ap.parse_args(argv)
    out = {"cpus": os.cpu_count(), "loadavg_start": os.getloadavg(), "bandwidth_gb_s": streaming_bandwidth() / 1e9,
           "sizes": []}
    with tempfile.TemporaryDirectory() as tmp:
        for spec in args.sizes:
            parts = spec.split(":")
            dim, n = int(parts[0]), int(float(parts[1]))
            reps = int(parts[2]) if len(parts) > 2 else (args.repeats_million if n >= 1_000_000 else args.repeats)
            report_reps = (1 if n >= 1_000_000 else reps) if ":".join(parts[:2]) in args.report else 0
            row = run_size(dim, n, reps, report_reps, Path(tmp))
            if row["iterations"]:
                bound = row["iterations"] * matrix_bytes(dim, row["particles"], row["contacts"]) / (out["bandwidth_gb_s"] * 1e9)
                row["cg_bandwidth_bound_s"] = bound
                row["solve_over_bound"] = statistics.median(r["dem_timings"]["solve"] for r in row["runs"]) / bound
                if all("solver_setup" in r["dem_timings"] for r in row["runs"]):  # CG alone, the setup left out
                    row["cg_s"] = statistics.median(r["dem_timings"]["solve"] - r["dem_timings"]["solver_setup"]
                                                    for r in row["runs"])
                    row["cg_over_bound"] = row["cg_s"] / bound
            if ":".join(parts[:2]) in args.compare:
                if n < 1_000_000:
                    base = superlu_script(dim, n)
                    row["superlu_script"] = base
                    row["wall_over_superlu_script"] = row["wall_s"] / base["scipy_total_s"]
                else:
                    row["other_solvers"] = other_solvers(dim, n)
            out["sizes"].append(row)
            print(json.dumps({k: v for k, v in row.items() if k != "runs"}), file=sys.stderr)
    for dim in (2, 3):  # growth of the wall time with N between consecutive sizes
        rows = [r for r in out["sizes"] if r["dim"] == dim]
        for a, b in zip(rows, rows[1:]):
            b[f"exponent_from_{a['n_target']:.0e}"] = math.log(b["wall_s"] / a["wall_s"]) / math.log(b["particles"] / a["particles"])
    out["loadavg_end"] = os.getloadavg()
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
