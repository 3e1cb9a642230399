"""Figure workers forked while a case solves, handed the report data when the solution is ready.

The figure workers of :func:`grainpolar.report.case.start_figures` are forked
after the solve, from a process that has imported and warmed matplotlib's
pyplot first: 0.8 s of one core (the import, the math-text parser, the fonts)
that the report's wall time waits for, since it holds the interpreter lock
beside the report's other work.  :func:`start` forks the workers instead when
the solve begins (``grainpolar run`` with the report): each lowers its
priority (``nice``), warms pyplot on the cores the solve leaves idle, and
waits.  When the report starts, :meth:`EarlyFigures.submit` hands them the
report data and the figure builders to draw:

* the packing and the contacts (and their arrays) they inherited at the fork,
  which the report data holds by identity, are not sent;
* the arrays of the solution (over 64 kB each) are written once, raw, to one
  file in ``/dev/shm`` (memory), which the workers map copy-on-write; the rest
  of the report data is pickled to each worker;
* the builders are named, not pickled: those of
  :data:`grainpolar.report.figures.FIGURES` only (an example's own builders
  are closures made after the solve: such a report draws as before).

The workers get back the caller's priority (where that is permitted), take
the builders from one queue, the longest first, as
:func:`~grainpolar.report.case.start_figures`'s pool does, and draw the same
files.  Where ``fork`` is not available or inside a forked worker,
:func:`start` returns None; for builders they cannot draw
(:meth:`EarlyFigures.usable`) they are closed and the figures drawn the usual
way; when a worker dies, the others are stopped and what is missing is drawn
in the caller.

At 2D 1e6 disks (``grainpolar run``, fresh output folders, interleaved) the
report's stage went from 2.77 to 2.05-2.21 s (medians of 4-6 runs) and its
share of the whole run from 25-28 % to 19.5 % (median of 15 pairs; docs/performance.md).
"""

from __future__ import annotations

import io
import mmap
import os
import pickle
import tempfile
import weakref
from pathlib import Path

import numpy as np

__all__ = ["EarlyFigures", "start"]

#: arrays at least this large go through the shared file, not the pickle
_SHARED_BYTES = 1 << 16
#: where the solution's arrays go for the workers, in order: memory (tmpfs), else the default temporary folder
SHARED_DIRS = ("/dev/shm", None)
#: the workers' niceness while they warm pyplot beside the solve, on the cores it leaves idle (2D 1e6
#: disks: the solve's time unchanged within its noise, 10.95 s against 11.21 s); :meth:`EarlyFigures.submit`
#: gives them back the caller's priority to draw, where that is permitted
NICE = 19


class _Pickler(pickle.Pickler):
    """Pickles the report data with inherited objects by reference and large arrays out of band."""

    def __init__(self, fh, inherited: dict):
        super().__init__(fh, protocol=5, buffer_callback=self._buffer)
        self._inherited = inherited  # id -> key
        self.buffers: list = []

    def _buffer(self, buf) -> bool:
        raw = buf.raw()
        if raw.nbytes < _SHARED_BYTES:
            return True  # in band
        self.buffers.append(raw)
        return False

    def persistent_id(self, obj):
        key = self._inherited.get(id(obj))
        return None if key is None else ("inherited", key)


class _Unpickler(pickle.Unpickler):
    def __init__(self, fh, inherited: dict, buffers):
        super().__init__(fh, buffers=buffers)
        self._inherited = inherited

    def persistent_load(self, pid):
        return self._inherited[pid[1]]


def _inherited_objects(packing, contacts) -> dict:
    """Key -> object of everything the workers inherit and the report data may hold."""
    objs = {"packing": packing, "contacts": contacts}
    for name in ("i", "j", "normal", "gap"):
        a = getattr(contacts, name, None)
        if isinstance(a, np.ndarray):
            objs[f"contacts.{name}"] = a
    for name in ("centres", "radii", "ids", "extent"):
        a = getattr(packing, name, None)
        if isinstance(a, np.ndarray):
            objs[f"packing.{name}"] = a
    return objs


def _worker(conn, jobs, results, packing, contacts, others) -> None:  # results: this worker's end of its result pipe
    """A figure worker: warm pyplot, wait for the report data, draw builders from ``jobs`` until a None."""
    for c in others:  # the caller's ends of the data pipes, inherited: closed, so that the caller's close is an EOF here
        c.close()
    try:
        os.nice(NICE)
    except OSError:  # pragma: no cover - not permitted: draw at the usual priority
        pass
    from . import case as report_case

    report_case._warm_pyplot()
    try:
        msg = conn.recv()
    except EOFError:  # the caller went without a report
        return
    if msg is None:
        return
    payload, path, spans, fig_dir, formats, names = msg
    buffers = []
    if spans:
        with open(path, "rb") as fh:
            view = memoryview(mmap.mmap(fh.fileno(), 0, flags=mmap.MAP_PRIVATE,
                                        prot=mmap.PROT_READ | mmap.PROT_WRITE))
        buffers = [view[a:b] for a, b in spans]
    data = _Unpickler(io.BytesIO(payload), _inherited_objects(packing, contacts), buffers).load()
    from .figures import FIGURES

    by_name = {b.__name__: b for b in FIGURES}
    while True:
        k = jobs.get()
        if k is None:
            break
        try:
            out = (k, True, report_case._draw_builder(by_name[names[k]], Path(fig_dir), data, formats))
        except BaseException as exc:  # noqa: BLE001  (handed to the caller, raised there)
            out = (k, False, exc)
        results.send(out)
    results.close()


class EarlyFigures:
    """Figure workers forked at the start of a solve (:func:`start`)."""

    def __init__(self, packing, contacts, workers: int):
        import multiprocessing as mp

        ctx = mp.get_context("fork")
        self._inherited = {id(o): k for k, o in _inherited_objects(packing, contacts).items()}
        self._keep = (packing, contacts)  # the ids above stay theirs while the workers may refer to them
        self._jobs = ctx.SimpleQueue()
        self._conns, self._outs, self._procs = [], [], []
        for _ in range(workers):
            recv, send = ctx.Pipe(duplex=False)
            out_r, out_w = ctx.Pipe(duplex=False)
            others = [*self._conns, send]
            p = ctx.Process(target=_worker, args=(recv, self._jobs, out_w, packing, contacts, others),
                            daemon=True, name="grainpolar-figures")
            p.start()
            recv.close()
            out_w.close()
            self._conns.append(send)
            self._outs.append(out_r)
            self._procs.append(p)
        self._submitted = False
        # dropped without close() (a case result never written): the workers' pipes close, and they end
        self._finalizer = weakref.finalize(self, _close_pipes, list(self._conns))
        self._tmp = None

    @property
    def workers(self) -> int:
        return len(self._procs)

    def usable(self, data, builders) -> bool:
        """Whether these workers can draw ``builders`` for ``data`` (named report builders, the inherited packing)."""
        from .figures import FIGURES

        known = {b.__name__ for b in FIGURES}
        return (bool(self._procs) and all(getattr(b, "__name__", None) in known for b in builders)
                and data.packing is self._keep[0] and all(p.is_alive() for p in self._procs))

    def submit(self, fig_dir, data, formats, builders):
        """Hand the workers ``data`` and start drawing ``builders``; a :class:`~grainpolar.report.case.FigureJob`."""
        from .case import FigureJob, _cost_rank

        fig_dir = Path(fig_dir)
        fig_dir.mkdir(parents=True, exist_ok=True)
        fh = io.BytesIO()
        pickler = _Pickler(fh, self._inherited)
        pickler.dump(data)
        path, spans = self._share(pickler.buffers) if pickler.buffers else (None, [])
        names = [b.__name__ for b in builders]
        msg = (fh.getvalue(), path, spans, str(fig_dir), tuple(formats), names)
        mine = os.getpriority(os.PRIO_PROCESS, 0)
        for p in self._procs:  # drawing is the report's critical path: back to this process's priority, if allowed
            try:
                os.setpriority(os.PRIO_PROCESS, p.pid, mine)
            except OSError:  # not permitted (an unprivileged user cannot raise a priority): they draw at NICE
                pass
        self._submitted = True
        for conn, p in zip(self._conns, self._procs):
            if not p.is_alive():  # died: its builders are drawn by the others or here (no write to a dead pipe)
                continue
            try:
                conn.send(msg)
            except OSError:  # pragma: no cover - died just now
                pass
        for k in sorted(range(len(builders)), key=lambda k: _cost_rank(builders[k])):
            self._jobs.put(k)
        for _ in self._procs:
            self._jobs.put(None)
        results = _Results(self, fig_dir, data, formats, builders)
        return FigureJob(fig_dir, data, formats, builders, pool=_Collector(self), jobs=results)

    def _share(self, buffers) -> tuple[str, list]:
        """Write the out-of-band buffers to one file (in the first of :data:`SHARED_DIRS` with room): path, spans."""
        error = None
        for where in SHARED_DIRS:
            tmp = None
            try:
                tmp = tempfile.TemporaryDirectory(prefix="grainpolar-report-", dir=where)
                path = os.path.join(tmp.name, "arrays")
                spans, offset = [], 0
                with open(path, "wb") as out:
                    for b in buffers:
                        pad = -offset % 64  # each array aligned (a bool array's odd length would misalign the next)
                        out.write(b"\0" * pad)
                        offset += pad
                        out.write(b)
                        spans.append((offset, offset + b.nbytes))
                        offset += b.nbytes
            except OSError as exc:  # no such folder, no room (a container's /dev/shm is often 64 MB)
                error = exc
                if tmp is not None:
                    tmp.cleanup()
                continue
            self._tmp = tmp
            return path, spans
        raise error

    def close(self) -> None:
        """Stop the workers and remove the shared file.

        Nothing is written to a worker here: a pipe whose reader has ended
        raises SIGPIPE, which a library's signal handler (PETSc's, once
        petsc4py is imported) turns into an abort.  Workers that were given
        no data are killed (they were only warming pyplot or waiting); those
        drawing have their builders' end of the queue and end by themselves.
        """
        self._finalizer.detach()
        for conn in self._conns:
            conn.close()
        self._conns = []
        for p in self._procs:
            if self._submitted:
                p.join(timeout=5)
            if p.is_alive():
                p.kill()
            p.join()
        self._procs = []
        for out in self._outs:
            out.close()
        self._outs = []
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


def _close_pipes(conns) -> None:
    for conn in conns:
        conn.close()


class _Results:
    """``jobs[k].result()`` of :class:`~grainpolar.report.case.FigureJob`: builder k's figures, from the workers."""

    def __init__(self, early: EarlyFigures, fig_dir, data, formats, builders):
        self._early, self._done = early, {}
        self._fig_dir, self._data, self._formats, self._builders = fig_dir, data, formats, builders

    def __getitem__(self, k):
        return _Future(self, k)

    def wait(self, k):
        from multiprocessing.connection import wait

        early = self._early
        live = list(early._outs)
        while k not in self._done and live:
            for conn in wait(live):
                try:
                    j, ok, value = conn.recv()
                except EOFError:  # the worker ended: done with its jobs, or died (killed, out of memory)
                    live.remove(conn)
                    continue
                self._done[j] = (ok, value)
        if k not in self._done:
            # a worker died and left builders undone: the others are stopped, and what is missing drawn here
            from .case import _draw_builder

            early.close()
            for j in range(len(self._builders)):
                if j not in self._done:
                    self._done[j] = (True, _draw_builder(self._builders[j], self._fig_dir, self._data,
                                                         self._formats))
        ok, value = self._done[k]
        if not ok:
            raise value
        return value


class _Future:
    def __init__(self, results: _Results, k: int):
        self._results, self._k = results, k

    def result(self):
        return self._results.wait(self._k)


class _Collector:
    """The ``pool`` of a :class:`~grainpolar.report.case.FigureJob`: its shutdown closes the workers."""

    def __init__(self, early: EarlyFigures):
        self._early = early

    def shutdown(self, wait=True, cancel_futures=True) -> None:
        self._early.close()


def start(packing, contacts, workers: int | None = None) -> EarlyFigures | None:
    """Fork the figure workers now (see the module notes); None where that is not possible."""
    import multiprocessing as mp

    if "fork" not in mp.get_all_start_methods() or mp.current_process().daemon:
        return None
    n = min(os.cpu_count() or 1, 2) if workers is None else int(workers)
    if n < 1:
        return None
    try:
        return EarlyFigures(packing, contacts, n)
    except OSError:  # no fork (memory, process limits): the figures are drawn the usual way
        return None
