"""One function run in a forked process beside the caller's work, its result collected later.

``grainpolar run`` computes the report's inputs (the assembly tensor, ...)
this way while the DEM solves: the solve keeps one core busy and the
machine's other core is idle until the report starts (at 1e6 disks they
take about 1 s).
The child inherits the arguments by ``fork``: nothing is pickled but the
result.  Where ``fork`` is not available (or inside a forked worker) the
function runs in the caller when the result is asked for.
"""

from __future__ import annotations

import multiprocessing as mp

__all__ = ["Pending", "start"]


class Pending:
    """A result being computed; :meth:`result` waits for it (or computes it here)."""

    def __init__(self, fn, args, process=None, conn=None):
        self._fn, self._args = fn, args
        self._process, self._conn = process, conn

    def result(self):
        """The function's return value; its exception is raised here."""
        if self._process is None:
            return self._fn(*self._args)
        try:
            ok, value = self._conn.recv()
        except EOFError:  # the child died (killed, out of memory): compute it here instead
            ok, value = True, self._fn(*self._args)
        finally:
            self._conn.close()
            self._process.join()
            self._process = None
        if not ok:
            raise value
        return value

    def cancel(self) -> None:
        """Stop the child, if any, without waiting for its result."""
        if self._process is not None:
            # SIGKILL, not SIGTERM: the child inherits the CLI's SIGTERM handler, and a handler that raises while
            # the child is still inside multiprocessing's start-up lets the child run on in the caller's code
            self._process.kill()
            self._process.join()
            self._conn.close()
            self._process = None


def _run(conn, fn, args) -> None:
    try:
        value = (True, fn(*args))
    except BaseException as exc:  # noqa: BLE001  (handed to the parent, raised there)
        value = (False, exc)
    conn.send(value)
    conn.close()


def start(fn, *args) -> Pending:
    """Start ``fn(*args)`` in a forked process; the caller goes on at once.

    Parameters
    ----------
    fn : callable
        Its return value (and any exception) must pickle.
    *args
        Inherited by the child, not pickled.

    Returns
    -------
    Pending
    """
    if "fork" not in mp.get_all_start_methods() or mp.current_process().daemon:
        return Pending(fn, args)
    ctx = mp.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    process = ctx.Process(target=_run, args=(send, fn, args), daemon=True)
    try:
        process.start()
    except OSError:  # no fork (memory, process limits): computed in the caller
        recv.close()
        send.close()
        return Pending(fn, args)
    send.close()
    return Pending(fn, args, process, recv)
