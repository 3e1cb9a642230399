"""numba imported, and its registries loaded, on a thread while a large packing is read.

The first compiled kernel of a process (:mod:`grainpolar.block_sparse`,
:mod:`grainpolar._assembly_kernels`, :mod:`grainpolar._tensor_kernels`) pays
about 0.5 s on two cores (numba 0.68): 0.18 s to import numba, then about
0.3 s on its first cached function for the typing and lowering registries
(they import ``scipy.linalg``, cffi and pycparser on the way).  After that a
cached kernel loads in about 5 ms.  Both are imports, done here beside the
read of the packing (pyarrow's CSV reader and the k-d tree release the GIL).

The kernels themselves still load on first use, on the calling thread: a
parallel kernel starts numba's worker threads, and the TBB layer must start
them on the thread that later forks (the report's workers), else it warns at
every fork.  A fork waits for this thread (``os.register_at_fork``): a child
forked while it holds import locks could hang on its first import.
"""

from __future__ import annotations

import os
import sys
import threading

__all__ = ["PRELOAD_BYTES", "start", "join", "loaded"]

#: a packing file at least this large is read beside the preload: about 16,000 disks or 13,000
#: spheres as written by :func:`grainpolar.io.write_packing`, where the compiled assembly (2D, from
#: 20,000 disks) or the AMG solver (3D, from about 1,000 spheres) is used
PRELOAD_BYTES = 1 << 20

_THREAD: list = []  # the preload's thread, once started
_FORK_HOOK: list = []  # [True] once the fork hook is registered
_DONE: list = []  # [True] once the preload has loaded the registries


def _load() -> None:
    try:
        import numba  # noqa: F401
        from numba.core.compiler_lock import global_compiler_lock
        from numba.core.registry import cpu_target

        with global_compiler_lock:  # what numba's own first compile does, under the lock it takes for it
            cpu_target.typing_context.refresh()
            cpu_target.target_context.refresh()
        _DONE.append(True)
    except Exception:  # noqa: BLE001  (an optimisation only: the first kernel does it instead)
        pass


def start() -> bool:
    """Start the preload thread unless numba is imported already; True if it runs now."""
    if _THREAD or "numba" in sys.modules:
        return False
    if not _FORK_HOOK:
        os.register_at_fork(before=join)
        _FORK_HOOK.append(True)
    thread = threading.Thread(target=_load, name="grainpolar-numba-preload", daemon=True)
    _THREAD.append(thread)
    thread.start()
    return True


def join() -> None:
    """Wait for the preload thread, if one was started (a no-op on the thread itself)."""
    if _THREAD and _THREAD[0] is not threading.current_thread():
        _THREAD[0].join()


def loaded() -> bool:
    """Whether this process has paid numba's first load (about 0.45 s): the preload ended, or the kernels are in use.

    :func:`grainpolar.solvers.choose_solver` takes the direct solver further when it has not (a fresh
    process's first AMG solve pays it).  The kernel modules import :mod:`grainpolar.block_sparse`.
    """
    return bool(_DONE) or "grainpolar.block_sparse" in sys.modules
