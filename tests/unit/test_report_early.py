"""The report's figure workers forked while a case solves (grainpolar.report.early)."""

from __future__ import annotations

import gc
import multiprocessing as mp
import shutil
import time

import matplotlib

matplotlib.use("Agg")

import pytest  # noqa: E402

from grainpolar.case import load_case, run_case  # noqa: E402
from grainpolar.report import early  # noqa: E402
from grainpolar.report import figures as F  # noqa: E402
from grainpolar.report.case import draw_figures, write_case_report  # noqa: E402
from grainpolar.report.data import DATA_FILE, ReportData  # noqa: E402
from grainpolar.results import write_results  # noqa: E402

from casefiles import DATA, HEAD, PRESSURE, write  # noqa: E402

pytestmark = pytest.mark.skipif("fork" not in mp.get_all_start_methods(), reason="needs fork")

CASE = HEAD + PRESSURE + """
[solve]
methods = ["dem", "mfem"]

[mfem]
elements = [2, 2]
"""


@pytest.fixture()
def case(tmp_path):
    shutil.copy(DATA / "packing.csv", tmp_path / "packing.csv")
    return load_case(write(tmp_path, CASE))


@pytest.fixture()
def sigpipes():
    """SIGPIPEs this process receives: a library's handler (PETSc's, once petsc4py is imported) aborts on one."""
    import signal

    got = []
    old = signal.signal(signal.SIGPIPE, lambda *a: got.append(a[0]))
    yield got
    signal.signal(signal.SIGPIPE, old)


def _alive(procs) -> bool:
    return any(p.is_alive() for p in procs)


def _ended(procs, seconds=30.0) -> bool:  # 10 s was missed once with two long runs sharing the 2 cores
    t0 = time.perf_counter()
    while _alive(procs) and time.perf_counter() - t0 < seconds:
        time.sleep(0.05)
    return not _alive(procs)


def _pngs(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.png"))}


def test_workers_forked_at_the_solve_draw_the_report_and_are_closed(case, tmp_path, sigpipes):
    res = run_case(case, report_inputs=True)
    workers = res.figure_workers
    assert isinstance(workers, early.EarlyFigures) and workers.workers >= 1
    procs = list(workers._procs)
    assert _alive(procs)  # warming pyplot or waiting for the data
    out = write_results(res, tmp_path / "out", report=True)
    assert res.figure_workers is None and _ended(procs)
    drawn = _pngs(out / "figures")
    assert len(drawn) == 15
    # the same figures as drawn the usual way (forked after the solve) from the data the report saved
    usual = draw_figures(tmp_path / "usual", ReportData.load(out / DATA_FILE), formats=("png",))
    assert len(usual) == 15
    assert _pngs(tmp_path / "usual") == drawn
    assert not list((out / "figures").glob("*.tmp"))
    assert sigpipes == []


def test_no_workers_without_the_report_or_in_a_result_not_written(case, tmp_path, sigpipes):
    assert run_case(case).figure_workers is None
    res = run_case(case, report_inputs=True)
    procs = list(res.figure_workers._procs)
    write_results(res, tmp_path / "tables", report=False)  # not wanted: closed
    assert res.figure_workers is None and _ended(procs)
    res = run_case(case, report_inputs=True)
    procs = list(res.figure_workers._procs)
    del res  # dropped unwritten: the workers' pipes close and they end
    gc.collect()
    assert _ended(procs)
    assert sigpipes == []


def test_dead_workers_leave_their_figures_to_the_caller(case, tmp_path, sigpipes):
    """Nothing is written to a dead worker's pipe (the SIGPIPE crashed the suite once PETSc was imported)."""
    res = run_case(case, report_inputs=True)
    data = ReportData.from_case_result(res).single_precision()
    workers = res.figure_workers
    for p in workers._procs:
        p.kill()
        p.join()
    builders = [F.fig_settlement_profile, F.fig_force_chains]
    job = workers.submit(tmp_path / "figs", data, ("png",), builders)
    drawn = job.collect()
    assert [p[0].name for p, _ in drawn] == ["settlement_profile.png", "force_chains.png"]
    usual = draw_figures(tmp_path / "usual", data, formats=("png",), builders=builders, workers=1)
    assert [p[0].read_bytes() for p, _ in drawn] == [p[0].read_bytes() for p, _ in usual]
    workers.close()
    assert sigpipes == []


def test_an_example_s_own_builders_are_drawn_the_usual_way(case, tmp_path):
    res = run_case(case, report_inputs=True)
    data = ReportData.from_case_result(res)
    workers = res.figure_workers
    procs = list(workers._procs)

    def fig_own(d):  # a closure: the early workers cannot draw it
        return F.fig_settlement_profile(d)

    assert not workers.usable(data, [fig_own] + list(F.FIGURES))
    info = write_case_report(tmp_path / "rep", data, figure_builders=[fig_own], paraview=False, early=workers)
    assert _ended(procs)
    assert len(info["figures"]) == 16 and (tmp_path / "rep" / "report.html").is_file()


def test_without_room_in_memory_the_arrays_go_to_the_temporary_folder(case, tmp_path, monkeypatch):
    """A container's /dev/shm is often 64 MB: a folder that cannot take the file is skipped."""
    monkeypatch.setattr(early, "SHARED_DIRS", ("/proc", None))  # /proc takes no new folder
    res = run_case(case, report_inputs=True)
    out = write_results(res, tmp_path / "out", report=True)
    assert len(_pngs(out / "figures")) == 15
    monkeypatch.setattr(early, "SHARED_DIRS", ("/proc",))  # nowhere: drawn the usual way
    res = run_case(case, report_inputs=True)
    procs = list(res.figure_workers._procs)
    out = write_results(res, tmp_path / "out2", report=True)
    assert _ended(procs) and _pngs(out / "figures") == _pngs(tmp_path / "out" / "figures")
