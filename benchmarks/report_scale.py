"""How long the case report takes against the solve, and how big it is (issue 12).

    python benchmarks/report_scale.py N [N ...] --out DIR

For each N: a jittered hexagonal packing of about N disks (benchmarks/packings.py),
a strip load on the top from the left (symmetry) side over a quarter of the
width, solved by the DEM and MFEM (quad9 mesh); prints and writes JSON with
the solve time, the time of the tables alone, of the report data, the
ParaView files, the figures and the document, and the size of report.html.

Measured (2 cores shared with other work, load 2-3; seconds):

    N      solve  report  paraview  figures  data  html
    1e3     0.25   16.6     0.10     16.2    0.02  4.6 MB
    1e5     7.0    12.1     0.09     11.5    0.45  1.2 MB
    1e6    41.9    19.0     2.0      12.2    4.0   1.2 MB   (report / solve 0.45; paraview was 19.1 s with meshio's zlib)

The figures cost about the same at every size (15 figures, PNG and SVG); at 1e6
the report data (the assembly tensor and report_data.npz, 490 MB) is the next cost.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

CASE = """title = "strip load on {n} disks"
[packing]
file = "packing.csv"
[springs]
kn = 1000.0
ks = 400.0
gt = 100.0
[[support]]
side = "bottom"
ux = 0.0
uy = 0.0
[[support]]
side = "left"
ux = 0.0
rot = 0.0
[[support]]
side = "right"
ux = 0.0
[[load]]
kind = "pressure"
side = "top"
from = {a}
to = {b}
value = 75.0
[solve]
methods = ["dem", "mfem"]
[mfem]
elements = [{m}, {m}]
order = 2
"""


def _cpu() -> float:
    """CPU seconds of this process and its finished children (the forked figure workers)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def one(n: int, root: Path) -> dict:
    from packings import hex_packing

    from grainpolar.case import load_case, run_case
    from grainpolar.io import write_packing
    from grainpolar.report.case import write_case_report
    from grainpolar.report.data import ReportData

    folder = root / f"n{n}"
    folder.mkdir(parents=True, exist_ok=True)
    p = hex_packing(n)
    write_packing(folder / "packing.csv", p)
    e = p.extent
    m = max(2, int(round((p.n / 400) ** 0.5)))
    (folder / "case.toml").write_text(CASE.format(n=p.n, a=e[0], b=e[0] + 0.25 * (e[2] - e[0]), m=min(m, 60)))
    t0, c0 = time.perf_counter(), _cpu()
    res = run_case(load_case(folder / "case.toml"))
    solve, solve_cpu = time.perf_counter() - t0, _cpu() - c0
    out = folder / "out"
    out.mkdir(exist_ok=True)
    c0 = _cpu()
    t0 = time.perf_counter()
    data = ReportData.from_case_result(res)
    data_s = time.perf_counter() - t0
    info = write_case_report(out, data, save_data=True)  # as grainpolar run: the npz written beside the figures
    sec = info["seconds"] | {"data": data_s}
    total = sum(sec.values())
    report_cpu = _cpu() - c0
    row = {"n": p.n, "contacts": res.contacts.n, "solve_s": solve, "report_s": sec, "report_total_s": total,
           "report_over_solve": total / solve, "solve_cpu_s": solve_cpu, "report_cpu_s": report_cpu,
           "report_over_solve_cpu": report_cpu / solve_cpu, "load_average": os.getloadavg()[0],
           "html_MB": (out / "report.html").stat().st_size / 1e6, "figures": len(info["figures"])}
    print(json.dumps(row), flush=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("n", type=int, nargs="+")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--repeat", type=int, default=1, help="runs of each size; the median row is printed last")
    args = ap.parse_args(argv)
    rows = []
    for n in args.n:
        runs = [one(n, args.out) for _ in range(max(1, args.repeat))]
        if len(runs) > 1:
            med = {k: statistics.median(r[k] for r in runs) for k in
                   ("solve_s", "report_total_s", "report_over_solve", "solve_cpu_s", "report_cpu_s",
                    "report_over_solve_cpu", "load_average")}
            print(json.dumps({"n": runs[0]["n"], "median_of": len(runs)} | med), flush=True)
        rows += runs
    (args.out / "report_scale.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
