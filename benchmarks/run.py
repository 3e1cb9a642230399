"""Performance benchmarks of the static DEM: per stage times, throughput and peak memory.

Usage::

    python benchmarks/run.py              # 2D 1e4, 1e5, 1e6 disks; 3D 1e4, 1e5 spheres; the SuperLU baseline
    python benchmarks/run.py --quick      # the 1e4 sizes only (a smoke test, < 60 s)
    python benchmarks/run.py --no-write   # print the JSON, do not write benchmarks/results.json

MFEM against the DEM (benchmarks/mfem_scale.py) runs on the 2D 1e6 packing
(1e4 with --quick) for the meshes of ``MFEM_MESHES``, in ``--repeats-large``
fresh processes (medians reported; the details are those of the first run).

Each run of each size is a fresh subprocess (so its peak RSS is its own and
no page or cache warmed by another size helps it): it writes the packing as
CSV, reads it back, detects the contacts, solves a strip-load problem with
:func:`grainpolar.dem.solve_dem` (rtol 1e-8) and then times the assembly on
its own (contacts per second, peak extra memory by tracemalloc against the
size of the final matrix).  Every size reports the median of 3 runs (the 2D
1e6 case and MFEM: ``--repeats-large``, 1 for a quicker look).

The baseline is what a user would write with scipy: per-contact
``B^T K^c B`` blocks by matrix products, COO triplets -> CSR, the free rows
and columns sliced out, ``scipy.sparse.linalg.spsolve`` (SuperLU).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
RTOL = 1e-8
TOL = 0.01

#: (name, dim, particles); the quick set is the 1e4 sizes
CASES = [
    ("2d_1e4", 2, 10_000),
    ("2d_1e5", 2, 100_000),
    ("2d_1e6", 2, 1_000_000),
    ("3d_1e4", 3, 10_000),
    ("3d_1e5", 3, 100_000),
]
QUICK = ("2d_1e4", "3d_1e4")
LARGE = ("2d_1e6",)

TARGETS = {
    # name: (description, measured key, limit, sense)
    "2d_1e6_time": ("2D 1e6 disks end to end [s]", ("2d_1e6", "end_to_end_s"), 30.0, "<="),
    "2d_1e6_rss": ("2D 1e6 disks peak RSS [GB]", ("2d_1e6", "peak_rss_gb"), 4.0, "<="),
    "3d_1e5_time": ("3D 1e5 spheres end to end [s]", ("3d_1e5", "end_to_end_s"), 20.0, "<="),
    "3d_1e5_rss": ("3D 1e5 spheres peak RSS [GB]", ("3d_1e5", "peak_rss_gb"), 2.5, "<="),
    "asm_2d": ("assembly 2D 1e6 [contacts/s]", ("2d_1e6", "assembly_contacts_per_s"), 3e6, ">="),
    "asm_3d": ("assembly 3D 1e5 [contacts/s]", ("3d_1e5", "assembly_contacts_per_s"), 1e6, ">="),
    "asm_mem_2d": ("assembly 2D 1e6 peak extra / matrix", ("2d_1e6", "assembly_extra_over_matrix"), 2.0, "<="),
    "asm_mem_3d": ("assembly 3D 1e5 peak extra / matrix", ("3d_1e5", "assembly_extra_over_matrix"), 2.0, "<="),
    "superlu_ratio": ("obvious scipy SuperLU code / grainpolar at 2D 1e5 (assembly + solve)", ("baseline", "speedup_assembly_solve"), 10.0, ">="),
    "mfem_ratio": (
        "DEM / MFEM at 2D 1e6, quad4 elements of >= 100 particles, after contacts, to the particle movements",
        ("mfem", "dem_over_mfem_solution"), 10.0, ">=",
    ),
}

#: MFEM meshes (element:particles per element); the first is the one of the target
MFEM_MESHES = ["quad4:100", "quad9:150", "quad16:400"]


# ------------------------------------------------------------------ worker
def _rss_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # kB on Linux


def _write_read(packing, tmp: Path):
    """Write the packing as CSV and read it back; (packing, write s, read s, reader)."""
    import numpy as np

    from grainpolar.packing import Packing

    path = tmp / "packing.csv"
    box = packing.box
    try:
        from grainpolar.io import read_packing, write_packing
    except ImportError:  # grainpolar.io not there yet: plain numpy
        t0 = time.perf_counter()
        np.savetxt(path, np.column_stack([packing.centres, packing.radii]), delimiter=",", fmt="%.17g",
                   header=",".join(["x", "y", "z"][: packing.dim] + ["r"]), comments="")
        t1 = time.perf_counter()
        data = np.loadtxt(path, delimiter=",", skiprows=1)
        out = Packing(data[:, :-1], data[:, -1], box)
        return out, t1 - t0, time.perf_counter() - t1, "numpy.loadtxt"
    t0 = time.perf_counter()
    write_packing(path, packing)
    t1 = time.perf_counter()
    out = read_packing(path, box=box)
    return out, t1 - t0, time.perf_counter() - t1, "grainpolar.io.read_packing"


def _assembly_alone(packing, contacts, springs) -> dict:
    """Time the assembly on its own, then its peak extra memory by tracemalloc."""
    import gc
    import tracemalloc

    from grainpolar.dem import assemble_stiffness

    gc.collect()
    t0 = time.perf_counter()
    K, pattern = assemble_stiffness(packing, contacts, springs)
    sec = time.perf_counter() - t0
    matrix = K.data.nbytes + K.indices.nbytes + K.indptr.nbytes
    del K, pattern
    gc.collect()
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    K, pattern = assemble_stiffness(packing, contacts, springs)
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    del K, pattern
    return {
        "assembly_alone_s": sec,
        "assembly_contacts_per_s": contacts.n / sec if sec > 0 else None,
        "matrix_bytes": matrix,
        "assembly_peak_extra_bytes": peak,
        "assembly_extra_over_matrix": peak / matrix if matrix else None,
    }


def worker(spec: dict) -> dict:
    """One run of one size (in its own process)."""
    import gc

    sys.path.insert(0, str(HERE))
    import packings as P

    from grainpolar.contacts import detect_contacts
    from grainpolar.dem import solve_dem

    dim, n = spec["dim"], spec["n"]
    out = {"dim": dim, "n_target": n, "rss_after_import_gb": _rss_gb()}
    gen = P.packing(dim, n, seed=spec.get("seed", 0))
    with tempfile.TemporaryDirectory() as tmp:
        packing, t_write, t_read, reader = _write_read(gen, Path(tmp))
    del gen
    gc.collect()
    t0 = time.perf_counter()
    contacts = detect_contacts(packing, TOL)
    t_contacts = time.perf_counter() - t0
    springs = P.springs(dim)
    supports, loads = P.strip_problem(packing)
    res = solve_dem(packing, contacts, springs, supports, loads, solver=spec.get("solver", "auto"), rtol=RTOL)
    out.update(
        {
            "n_particles": packing.n,
            "n_contacts": contacts.n,
            "contacts_per_particle": contacts.n / packing.n,
            "dofs": res.dofs,
            "reader": reader,
            "write_s": t_write,
            "read_s": t_read,
            "contacts_s": t_contacts,
            **{f"{k}_s": v for k, v in res.timings.items()},
            "solve_dem_s": res.seconds,
            "end_to_end_s": t_read + t_contacts + res.seconds,
            "solver": res.solve_info.method,
            "solver_reason": res.solve_info.reason,
            "iterations": res.solve_info.iterations,
            "residual": res.residual,
            "max_settlement": float(-res.movements[:, 1].min()),
            "peak_rss_gb": _rss_gb(),
        }
    )
    del res
    gc.collect()
    out.update(_assembly_alone(packing, contacts, springs))
    return out


def mfem(spec: dict) -> dict:
    """MFEM against the DEM on one packing (benchmarks/mfem_scale.py), the first mesh flattened."""
    sys.path.insert(0, str(HERE))
    import mfem_scale

    out = mfem_scale.case(spec["n"], spec["meshes"])
    first = out["mfem"][0]
    flat = {k: v for k, v in first.items() if not isinstance(v, dict)}
    flat.update({"dem_solution_s": out["dem"]["solution_s"], "dem_with_post_s": out["dem"]["with_post_s"],
                 "dem_settlement": out["dem"]["settlement"], "peak_rss_gb": out["peak_rss_gb"]})
    return {**flat, "detail": out}


def baseline(spec: dict) -> dict:
    """The obvious scipy code (COO -> CSR, free-DOF slicing, spsolve) against grainpolar, same problem."""
    import numpy as np
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    sys.path.insert(0, str(HERE))
    import packings as P

    from grainpolar.boundary import constraints, load_vector
    from grainpolar.contacts import detect_contacts
    from grainpolar.dem import solve_dem
    from grainpolar.kinematics import contact_operator
    from grainpolar.springs import contact_stiffness

    dim, n = spec["dim"], spec["n"]
    packing = P.packing(dim, n)
    contacts = detect_contacts(packing, TOL)
    springs = P.springs(dim)
    supports, loads = P.strip_problem(packing)
    b = 3 if dim == 2 else 6
    nd = packing.n * b

    t0 = time.perf_counter()
    Kc = contact_stiffness(contacts, springs)
    Bi, Bj = contact_operator(contacts)
    Bc = np.concatenate([Bi, Bj], axis=2)  # D = [Bi Bj] [U_i; U_j]
    Ke = np.einsum("cma,cmn,cnb->cab", Bc, Kc, Bc)  # (C, 2b, 2b) element matrices
    dofs = np.concatenate([contacts.i[:, None] * b + np.arange(b), contacts.j[:, None] * b + np.arange(b)], axis=1)
    rows = np.repeat(dofs, 2 * b, axis=1).ravel()
    cols = np.tile(dofs, (1, 2 * b)).ravel()
    K = sp.coo_matrix((Ke.ravel(), (rows, cols)), shape=(nd, nd)).tocsr()
    t_asm = time.perf_counter() - t0
    t0 = time.perf_counter()
    cdofs, cvals = constraints(packing, supports, 0.05)
    f = load_vector(packing, loads)
    free = np.setdiff1d(np.arange(nd), cdofs)
    Kf = K[free]
    rhs = f[free] - Kf[:, cdofs] @ cvals
    u = np.zeros(nd)
    u[cdofs] = cvals
    u[free] = spsolve(Kf[:, free].tocsc(), rhs)
    t_solve = time.perf_counter() - t0
    base_rss = _rss_gb()

    res = solve_dem(packing, contacts, springs, supports, loads, solver=spec.get("solver", "auto"), rtol=RTOL)
    U = res.movements.ravel()
    gp = res.timings["assembly"] + res.timings["constraints"] + res.timings["solve"]
    return {
        "dim": dim,
        "n_particles": packing.n,
        "n_contacts": contacts.n,
        "scipy_assembly_s": t_asm,
        "scipy_solve_s": t_solve,
        "scipy_total_s": t_asm + t_solve,
        "scipy_peak_rss_gb": base_rss,
        "grainpolar_assembly_constraints_solve_s": gp,
        "grainpolar_solve_dem_s": res.seconds,
        "grainpolar_solver": res.solve_info.method,
        "speedup_assembly_solve": (t_asm + t_solve) / gp,
        "max_difference_over_max_displacement": float(np.abs(U - u).max() / np.abs(u).max()),
    }


# -------------------------------------------------------------------- main
def _spawn(kind: str, spec: dict, timeout: float) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), f"--{kind}", json.dumps(spec)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1:] or [f"exit {proc.returncode}"], "returncode": proc.returncode}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _median(runs: list[dict]) -> dict:
    ok = [r for r in runs if "error" not in r]
    if not ok:
        return {}
    med = {}
    for k, v in ok[0].items():
        vals = [r[k] for r in ok if isinstance(r.get(k), (int, float)) and not isinstance(r.get(k), bool)]
        med[k] = statistics.median(vals) if len(vals) == len(ok) and vals else v
    return med


def _machine() -> dict:
    import numpy
    import scipy

    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = None
    try:
        mem = round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)
    except (ValueError, OSError):
        pass
    info = {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "memory_gib": mem,
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
    }
    for mod in ("pyamg", "cholespy", "pypardiso"):
        try:
            info[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001 - optional
            info[mod] = None
    return info


def parser() -> argparse.ArgumentParser:
    """The command line; without options: every size, medians of 3 (what docs/performance.md documents)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="only the 1e4 sizes, one run each")
    ap.add_argument("--no-write", action="store_true", help="do not write benchmarks/results.json")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each small size (median reported)")
    ap.add_argument("--repeats-large", type=int, default=3,
                    help="runs of the 2D 1e6 size and of MFEM against the DEM (median reported)")
    ap.add_argument("--cases", default=None, help="comma-separated case names (default: all)")
    ap.add_argument("--solver", default="auto")
    ap.add_argument("--output", default=str(HERE / "results.json"))
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--baseline", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--mfem", default=None, help=argparse.SUPPRESS)
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)

    if args.worker is not None:
        print(json.dumps(worker(json.loads(args.worker))))
        return 0
    if args.baseline is not None:
        print(json.dumps(baseline(json.loads(args.baseline))))
        return 0
    if args.mfem is not None:
        print(json.dumps(mfem(json.loads(args.mfem))))
        return 0

    names = [c[0] for c in CASES]
    chosen = list(QUICK) if args.quick else (args.cases.split(",") if args.cases else names)
    t_start = time.perf_counter()
    result = {
        "machine": _machine(),
        "settings": {
            "rtol": RTOL,
            "contact_tolerance": TOL,
            "solver": args.solver,
            "repeats": 1 if args.quick else args.repeats,
            "repeats_large": 1 if args.quick else args.repeats_large,
            "quick": args.quick,
        },
        "loadavg_start": list(os.getloadavg()),
        "cases": {},
    }
    for name, dim, n in CASES:
        if name not in chosen:
            continue
        reps = 1 if args.quick else (args.repeats_large if name in LARGE else args.repeats)
        runs = [_spawn("worker", {"dim": dim, "n": n, "seed": 0, "solver": args.solver}, timeout=1800) for _ in range(reps)]
        result["cases"][name] = {"runs": len(runs), "median": _median(runs), "all": runs}
        print(f"# {name}: {json.dumps(result['cases'][name]['median'])}", file=sys.stderr, flush=True)
    bl = {"dim": 2, "n": 10_000 if args.quick else 100_000, "solver": args.solver}
    result["baseline"] = _spawn("baseline", bl, timeout=1800)
    mfem_spec = {"n": 10_000 if args.quick else 1_000_000, "meshes": MFEM_MESHES}
    mfem_runs = [_spawn("mfem", mfem_spec, timeout=1800) for _ in range(1 if args.quick else args.repeats_large)]
    result["mfem"] = {**_median(mfem_runs), "runs": len(mfem_runs),
                      "all": [{k: v for k, v in r.items() if k != "detail"} for r in mfem_runs]}
    result["loadavg_end"] = list(os.getloadavg())
    result["total_s"] = time.perf_counter() - t_start

    targets = {}
    for key, (desc, (case, field), limit, sense) in TARGETS.items():
        src = result[case] if case in ("baseline", "mfem") else result["cases"].get(case, {}).get("median", {})
        if case in ("baseline", "mfem") and args.quick:
            src = {}
        val = src.get(field)
        met = None if val is None else (val <= limit if sense == "<=" else val >= limit)
        targets[key] = {"target": desc, "limit": limit, "sense": sense, "measured": val, "met": met}
    result["targets"] = targets

    text = json.dumps(result, indent=2)
    if not args.no_write:
        Path(args.output).write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
