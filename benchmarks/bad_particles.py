"""Bad particles: time and peak memory of the neighbour searches on packings that used to blow up.

Each case runs in a fresh Python process; its peak resident memory is that
process's ``VmHWM`` (``/proc/self/status``, the interpreter and numpy included;
``ru_maxrss`` of the child would also count the parent's pages it was forked
with).  The files are written beforehand, outside the measurement.  Prints one JSON object::

    python benchmarks/bad_particles.py            # every case
    python benchmarks/bad_particles.py huge_disk_info coincident_1e6_read

Cases (issue 11, items 4 and 6):

* ``huge_disk_info``: ``grainpolar info`` on a CSV of 22,500 disks (r = 0.5, a square
  grid of spacing 1) in which one radius is 100 times the others (it overlaps about
  7,800 disks: an overlap warning, then the contacts).
* ``huge_disk_python``: the same file through ``read_packing`` and ``detect_contacts``.
* ``coincident_1e6_read``: ``grainpolar info`` on a CSV of 1e6 disks all at one centre
  (must fail with exit 2: duplicated particle).
* ``coincident_1e6_detect``: ``detect_contacts`` on a Packing of 1e6 coincident disks
  (ParameterError: coincident centres).
* ``clustered_1e6_detect``: ``detect_contacts`` on 1e6 distinct disks of radius 1 inside
  a 1e-3 square, 5e11 overlapping pairs (ResourceError before allocating).
* ``all_pairs_tolerance``: the 22,500-disk grid (no huge disk) at contact tolerance 1000,
  every pair a contact (ResourceError).
* ``detect_1e6_hex``: the benchmark's 2D 1e6 hexagonal packing (``packings.hex_packing``),
  contact detection time, for comparison with the figures of ``run.py``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
N_GRID = 150  # 150 x 150 = 22,500 disks
N_BIG = 1_000_000


def _grid(n: int = N_GRID):
    iy, ix = np.divmod(np.arange(n * n), n)
    centres = np.column_stack([ix, iy]).astype(float) + 0.5
    radii = np.full(n * n, 0.5)
    return centres, radii


def _write_csv(path: Path, centres: np.ndarray, radii: np.ndarray) -> None:
    from grainpolar.io import write_packing
    from grainpolar.packing import Packing

    write_packing(path, Packing(centres, radii))


def prepare(folder: Path) -> dict:
    """Write the input files once; returns their paths by name."""
    c, r = _grid()
    r_huge = r.copy()
    r_huge[(N_GRID // 2) * N_GRID + N_GRID // 2] = 50.0  # 100 x the others, mid-grid
    files = {"huge": folder / "huge_disk.csv", "coincident": folder / "coincident_1e6.csv"}
    _write_csv(files["huge"], c, r_huge)
    ids = np.arange(N_BIG)
    text = "id,x,y,r\n" + "".join(f"{k},0.5,0.5,0.5\n" for k in ids.tolist())
    files["coincident"].write_text(text)
    return {k: str(v) for k, v in files.items()}


# ------------------------------------------------------------------ the cases (in the child)
def _cli(argv) -> dict:
    import contextlib
    import io

    from grainpolar.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
    return {"exit": code, "stderr": lines[-3:]}


def _detect(packing, tol) -> dict:
    import warnings

    from grainpolar.contacts import detect_contacts
    from grainpolar.errors import GrainpolarError

    try:
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            c = detect_contacts(packing, tol)
        return {"contacts": c.n, "warnings": [str(x.message) for x in w]}
    except GrainpolarError as exc:
        return {"error": f"{type(exc).__name__}: {exc}"}


def case(name: str, files: dict) -> dict:
    from grainpolar.packing import Packing

    if name == "huge_disk_info":
        return _cli(["info", files["huge"]])
    if name == "huge_disk_python":
        import warnings

        from grainpolar.io import read_packing

        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p = read_packing(files["huge"])
        t_read = time.perf_counter() - t0
        t0 = time.perf_counter()
        out = _detect(p, 0.01)
        out.update(read_s=t_read, detect_s=time.perf_counter() - t0)
        return out
    if name == "coincident_1e6_read":
        return _cli(["info", files["coincident"]])
    if name == "coincident_1e6_detect":
        return _detect(Packing(np.full((N_BIG, 2), 0.5), np.full(N_BIG, 0.5)), 0.01)
    if name == "clustered_1e6_detect":
        x = np.random.default_rng(0).random((N_BIG, 2)) * 1e-3
        return _detect(Packing(x, np.ones(N_BIG)), 0.01)
    if name == "all_pairs_tolerance":
        c, r = _grid()
        return _detect(Packing(c, r), 1000.0)
    if name == "detect_1e6_hex":
        sys.path.insert(0, str(HERE))
        from packings import hex_packing

        p = hex_packing(N_BIG)
        t0 = time.perf_counter()
        out = _detect(p, 0.01)
        out["detect_s"] = time.perf_counter() - t0
        return out
    msg = f"unknown case {name!r}; expected one of {', '.join(CASES)}"
    raise SystemExit(msg)


CASES = (
    "huge_disk_info",
    "huge_disk_python",
    "coincident_1e6_read",
    "coincident_1e6_detect",
    "clustered_1e6_detect",
    "all_pairs_tolerance",
    "detect_1e6_hex",
)


def _peak_rss_mb() -> float | None:
    """This process's peak resident memory (VmHWM) [MiB], None where /proc is missing."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return round(float(line.split()[1]) / 1024.0, 1)
    except OSError:
        pass
    import resource

    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)


def _run_child(name: str, files: dict) -> dict:
    cmd = [sys.executable, __file__, "--child", name, json.dumps(files)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, check=False)
    result = {"case": name, "wall_s": round(time.perf_counter() - t0, 3)}
    try:
        result.update(json.loads(proc.stdout.strip().splitlines()[-1]))
    except (ValueError, IndexError):
        result["child_exit"] = proc.returncode
    return result


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["--child"]:
        t0 = time.perf_counter()
        res = case(argv[1], json.loads(argv[2]))
        res["case_s"] = round(time.perf_counter() - t0, 3)
        res["peak_rss_mb"] = _peak_rss_mb()
        print(json.dumps(res))
        return 0
    names = argv or list(CASES)
    with tempfile.TemporaryDirectory() as tmp:
        files = prepare(Path(tmp))
        results = [_run_child(name, files) for name in names]
    print(json.dumps({"cases": results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
