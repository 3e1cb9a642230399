"""Benchmark of the dense random packing generator.

Generates dense random packings of 1e4 and 1e5 disks and 1e4 spheres (radii
uniform in [0.4, 0.6], box sized for a solid fraction of about 0.84 in 2D
and 0.64 in 3D) and prints one JSON document to stdout::

    python benchmarks/bench_generate.py            # all cases
    python benchmarks/bench_generate.py --quick    # the 1e4 cases only

For each case: n, seconds, peak RSS in MB, solid fraction, mean number of
particle-particle contacts per particle at gap tolerance 0.01 (pairs with
``|x_j - x_i| <= (r_i + r_j)(1 + 0.01)``; wall contacts not counted) and at
0.001, the largest relative overlap and the fraction of particles with fewer
than d + 1 contacts (rattlers, roughly).  Each case runs in its own
process, so that its peak RSS is its own.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time

import numpy as np
from scipy.spatial import cKDTree

CASES = {
    "disks_1e4": (10_000, 2),
    "disks_1e5": (100_000, 2),
    "spheres_1e4": (10_000, 3),
}
QUICK = ("disks_1e4", "spheres_1e4")
TARGET_PHI = {2: 0.84, 3: 0.64}
RMIN, RMAX = 0.4, 0.6


def _box(n: int, dim: int) -> list[float]:
    """A square/cube holding n particles of radius U(0.4, 0.6) at the target solid fraction."""
    if dim == 2:
        mean_volume = math.pi * (RMAX**3 - RMIN**3) / (3 * (RMAX - RMIN))  # pi E[r^2]
    else:
        mean_volume = 4.0 / 3.0 * math.pi * (RMAX**4 - RMIN**4) / (4 * (RMAX - RMIN))  # 4/3 pi E[r^3]
    side = (n * mean_volume / TARGET_PHI[dim]) ** (1.0 / dim)
    return [0.0] * dim + [side] * dim


def _contact_stats(packing) -> dict:
    """Mean contacts per particle at tolerances 0.01 and 0.001, max overlap, rattler fraction."""
    x, r = packing.centres, packing.radii
    cand = cKDTree(x).query_pairs(2.0 * r.max() * 1.01, output_type="ndarray")
    dist = np.sqrt(np.sum((x[cand[:, 1]] - x[cand[:, 0]]) ** 2, axis=1))
    gap = dist / (r[cand[:, 0]] + r[cand[:, 1]]) - 1.0
    in_contact = cand[gap <= 0.01]
    per_particle = np.bincount(in_contact.ravel(), minlength=packing.n)
    return {
        "mean_contacts_tol_0.01": round(2.0 * in_contact.shape[0] / packing.n, 4),
        "mean_contacts_tol_0.001": round(2.0 * np.count_nonzero(gap <= 0.001) / packing.n, 4),
        "max_relative_overlap": float(max(0.0, -gap.min())),
        "fraction_below_d_plus_1_contacts": round(float(np.mean(per_particle < packing.dim + 1)), 4),
    }


def run_case(name: str) -> dict:
    """Generate one case in this process and measure it."""
    from grainpolar.generate import RadiusDistribution, random_packing

    n, dim = CASES[name]
    t0 = time.perf_counter()
    packing = random_packing(n, _box(n, dim), RadiusDistribution.uniform(RMIN, RMAX), seed=0)
    seconds = time.perf_counter() - t0
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kB on Linux
    return {
        "case": name,
        "n": n,
        "dim": dim,
        "seconds": round(seconds, 2),
        "peak_rss_mb": round(peak_kb / 1024.0, 1),
        "solid_fraction": round(packing.solid_fraction, 4),
        **_contact_stats(packing),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the 1e4 cases")
    parser.add_argument("--case", choices=sorted(CASES), help=argparse.SUPPRESS)  # child process
    args = parser.parse_args(argv)
    if args.case:
        print(json.dumps(run_case(args.case)))
        return 0
    results = []
    for name in QUICK if args.quick else CASES:
        out = subprocess.run(
            [sys.executable, os.path.abspath(__file__), "--case", name],
            check=True,
            capture_output=True,
            text=True,
        )
        results.append(json.loads(out.stdout.strip().splitlines()[-1]))
    print(json.dumps({"cpus": len(os.sched_getaffinity(0)), "results": results}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
