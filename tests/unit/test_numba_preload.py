"""numba imported beside the read of a large packing (grainpolar._numba_preload)."""

import subprocess
import sys

import numpy as np

import grainpolar as gp
from grainpolar import _numba_preload
from grainpolar.case import load_case, run_case
from grainpolar.io import write_packing

from casefiles import HEAD, write  # noqa: E402

# In a fresh interpreter: numba is not imported yet by the test process.
_THREADS_PROBE = """
import sys
from grainpolar import _numba_preload as pre
assert "numba" not in sys.modules
assert pre.start() and not pre.start()
pre.join()
assert "numba" in sys.modules
from numba.core.registry import cpu_target
from numba.np.ufunc import parallel
# the registries are loaded (what costs 0.3 s on the first kernel), the worker threads are not started
print(bool(cpu_target.target_context._registries), parallel._is_initialized)
"""

_FORK_PROBE = """
import os, sys, threading, time
from grainpolar import _numba_preload as pre
done = []
def slow():
    time.sleep(0.5)
    done.append(True)
pre._load = slow
assert pre.start()
pid = os.fork()  # must wait for the preload: a child forked during an import could hang on its next one
if pid == 0:
    os._exit(0 if done else 3)
_, status = os.waitpid(pid, 0)
print("waited" if os.waitstatus_to_exitcode(status) == 0 else "forked early")
"""

_AMG_FORK_PROBE = """
import multiprocessing as mp
import grainpolar as gp
from grainpolar import _numba_preload as pre, block_sparse
from grainpolar.boundary import PressureLoad, Support
from grainpolar.dem import solve_dem
pre.start()
block_sparse.PARALLEL_BLOCKS = 10  # every level in chunks, as the test of block_sparse's own fork probe
p = gp.generate.hexagonal_lattice(100, 90, 0.5)
solve_dem(p, gp.detect_contacts(p, 0.01), gp.Springs(1000.0, 400.0, 100.0),
          [Support({"ux": 0.0, "uy": 0.0}, side="bottom")], [PressureLoad("top", 5.0)], solver="amg")
child = mp.get_context("fork").Process(target=print, args=("child",))
child.start()
child.join()
"""


def _run(code):
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)


def test_the_preload_loads_the_registries_but_starts_no_worker_threads():
    """The TBB layer must start numba's threads on the thread that forks: the preload leaves that to the kernels."""
    out = _run(_THREADS_PROBE)
    assert out.stdout.split() == ["True", "False"], out.stdout + out.stderr


def test_a_fork_waits_for_the_preload():
    out = _run(_FORK_PROBE)
    assert out.stdout.strip() == "waited", out.stdout + out.stderr


def test_a_fork_after_a_preloaded_amg_solve_says_nothing():
    out = _run(_AMG_FORK_PROBE)
    assert "child" in out.stdout and "fork" not in out.stderr.lower(), out.stderr


def _case(tmp_path, n):
    """The shared strip case's head (no box: the lattice sets it) and a pressure on the top, on an n x n lattice."""
    tmp_path.mkdir()
    write_packing(tmp_path / "packing.csv", gp.generate.hexagonal_lattice(n, n, 0.5))
    head = HEAD.replace("box = [0.0, 0.0, 5.0, 4.5]\n", "")
    return load_case(write(tmp_path, head + '\n[[load]]\nkind = "pressure"\nside = "top"\nvalue = 10.0\n'))


def test_run_case_preloads_for_a_large_packing_file_only(tmp_path, monkeypatch):
    started = []
    monkeypatch.setattr(_numba_preload, "start", lambda: started.append(True) or True)
    monkeypatch.setattr(_numba_preload, "PRELOAD_BYTES", 10_000)
    small = _case(tmp_path / "small", 8)
    res = run_case(small)
    assert (small.packing_file.stat().st_size < 10_000) and not started
    big = _case(tmp_path / "big", 40)
    res_big = run_case(big)
    assert big.packing_file.stat().st_size >= 10_000 and started == [True]
    assert np.isfinite(res.settlement("dem")) and np.isfinite(res_big.settlement("dem"))
