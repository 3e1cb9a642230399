"""Output folders never lose a user's data (issue 11: data loss 1-3, 7; MemoryError; signals).

* ``--force`` replaces only a folder grainpolar wrote (its ``.grainpolar-output`` manifest,
  no file it does not list); an output folder that is or contains an input's folder is
  refused, with or without ``--force``;
* SIGTERM / SIGHUP during the write: old results intact, no temporary folder, exit 128 + signal;
* a 250-character output name works; a parent that is a file is named;
* a MemoryError is a user error (exit 2, one line), never an internal error.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from grainpolar import cli
from grainpolar import results as results_mod
from grainpolar.errors import Interrupted, OutputError, ResourceError
from grainpolar.output import MARKER, _signals_deferred, check_output_dir, read_manifest, staged_folder

from casefiles import HEAD, PRESSURE, write  # noqa: E402


posix_only = pytest.mark.skipif(not hasattr(signal, "SIGHUP"), reason="POSIX signals")


def run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("grainpolar: error: "), err
    return lines[0]


def write_previous(case: Path, out: Path, force: bool = False) -> None:
    """Results of ``case`` written into ``out`` from Python (what an earlier run left)."""
    from grainpolar.case import load_case, run_case

    results_mod.write_results(run_case(load_case(case)), out, force=force)


def snapshot(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# ====================================================== 1. inputs are never deleted
def test_output_dir_dot_is_refused_with_and_without_force(folder, capsys):
    case = write(folder, HEAD + PRESSURE + '[output]\ndir = "."\n')
    before = snapshot(folder)
    for extra in ([], ["--force"]):
        code, out, err = run(capsys, "run", case, "--quiet", *extra)
        line = one_error_line(err)
        assert code == 2 and out == ""
        # names both paths: the output folder and the input it would delete
        assert f"{folder}: the output folder is the folder of the input case file {folder / 'case.toml'}" in line
        assert "choose an output folder that holds no input" in line
        assert snapshot(folder) == before  # the packing and the case survive


def test_output_dir_above_an_input_is_refused(tmp_path, capsys):
    packing = tmp_path / "data" / "deep" / "packing.csv"
    packing.parent.mkdir(parents=True)
    packing.write_bytes((Path(__file__).parents[1] / "data" / "yade_strip_small" / "packing.csv").read_bytes())
    (tmp_path / "cases").mkdir()
    case = write(tmp_path / "cases", HEAD.replace('"packing.csv"', '"../data/deep/packing.csv"') + PRESSURE)
    before = snapshot(tmp_path)
    out = tmp_path / "data"
    code, _, err = run(capsys, "run", case, "--out", out, "--force", "--quiet")
    assert code == 2
    assert one_error_line(err) == (f"grainpolar: error: {out}: the output folder contains the input packing.file "
                                   f"{tmp_path}/cases/../data/deep/packing.csv, which writing the results would delete; "
                                   f"choose an output folder that holds no input (e.g. a new subfolder)")
    assert snapshot(tmp_path) == before
    # a subfolder of the inputs' folder is fine
    from grainpolar.case import load_case

    inputs = load_case(case).inputs
    assert sorted(inputs) == ["case file", "packing.file"]
    assert check_output_dir(tmp_path / "cases" / "results", force=True, protect=inputs) == tmp_path / "cases" / "results"


def test_symlink_to_the_inputs_folder_is_refused(folder, capsys):
    case = write(folder, HEAD + PRESSURE)
    link = folder.parent / f"{folder.name}-link"
    link.symlink_to(folder, target_is_directory=True)
    try:
        code, _, err = run(capsys, "run", case, "--out", link, "--force", "--quiet")
        assert code == 2 and "is the folder of the input" in one_error_line(err)
        assert (folder / "packing.csv").is_file()
    finally:
        link.unlink()


def test_write_results_protects_the_case_inputs(folder):
    from grainpolar.case import load_case, run_case

    result = run_case(load_case(write(folder, HEAD + PRESSURE)))
    before = snapshot(folder)
    with pytest.raises(OutputError, match="is the folder of the input case file"):
        results_mod.write_results(result, folder, force=True)
    with pytest.raises(OutputError, match="contains the input case file"):
        results_mod.write_results(result, folder.parent, force=True)
    assert snapshot(folder) == before


def test_protect_labels_and_plain_paths(tmp_path):
    inp = tmp_path / "in.csv"
    inp.write_text("x")
    with pytest.raises(OutputError, match=r"input mesh\.file .*in\.csv"):
        check_output_dir(tmp_path, protect={"mesh.file": inp})
    with pytest.raises(OutputError, match=r"input .*in\.csv"):
        check_output_dir(tmp_path, protect=[inp])
    with pytest.raises(OutputError, match=r"input .*in\.csv"):
        check_output_dir(tmp_path, protect=inp)
    assert check_output_dir(tmp_path / "sub", protect=inp) == tmp_path / "sub"


def test_force_refuses_a_folder_grainpolar_did_not_write(folder, capsys):
    case = write(folder, HEAD + PRESSURE)
    mine = folder / "thesis"
    mine.mkdir()
    (mine / "chapter1.tex").write_text("years of work")
    code, _, err = run(capsys, "run", case, "--out", mine, "--force", "--quiet")
    line = one_error_line(err)
    assert code == 2
    assert line == (f"grainpolar: error: {mine}: --force (force=True) only replaces a folder that grainpolar wrote, "
                    f"and this one has no {MARKER} manifest; remove or rename it yourself, or choose another output folder")
    assert (mine / "chapter1.tex").read_text() == "years of work"
    assert sorted(p.name for p in folder.iterdir()) == ["case.toml", "packing.csv", "thesis"]


def test_force_refuses_user_files_added_to_a_grainpolar_folder(folder, capsys):
    case = write(folder, HEAD + PRESSURE)
    out = folder / "out"
    write_previous(case, out)
    manifest = read_manifest(out)
    assert manifest["written_by"] == "grainpolar"
    assert manifest["files"] == ["case.toml", "dem_particles.csv", "summary.json"]
    (out / "notes.txt").write_text("mine")
    (out / "plots").mkdir()
    (out / "plots" / "fig.png").write_text("mine too")
    code, _, err = run(capsys, "run", case, "--out", out, "--force", "--quiet")
    assert code == 2
    assert one_error_line(err) == (f"grainpolar: error: {out}: --force (force=True) would delete 2 file(s) that grainpolar "
                                   f"did not write (notes.txt, plots/fig.png); move them out or choose another output folder")
    assert (out / "notes.txt").read_text() == "mine" and (out / "plots" / "fig.png").is_file()
    (out / "notes.txt").unlink()
    (out / "plots" / "fig.png").unlink()
    write_previous(case, out, force=True)  # its own folder: replaced
    assert (out / "summary.json").is_file() and not (out / "plots").exists()


def test_a_forged_or_broken_marker_is_not_grainpolars(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "data.csv").write_text("1,2")
    for text in ("", "{", json.dumps({"files": ["data.csv"]}), json.dumps({"written_by": "grainpolar", "files": "data.csv"})):
        (out / MARKER).write_text(text)
        with pytest.raises(OutputError, match="no .grainpolar-output manifest"):
            check_output_dir(out, force=True)
    assert (out / "data.csv").is_file()


def test_folder_changed_while_writing_is_checked_again(tmp_path):
    out = tmp_path / "out"
    with staged_folder(out) as tmp:
        (tmp / "a.txt").write_text("a")
    with pytest.raises(OutputError, match=r"did not write \(late\.txt\)"):
        with staged_folder(out, force=True) as tmp:
            (tmp / "a.txt").write_text("b")
            (out / "late.txt").write_text("written meanwhile")
    assert (out / "a.txt").read_text() == "a" and (out / "late.txt").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_subfolder_rewritten_on_its_own_stays_grainpolars(tmp_path):
    out = tmp_path / "out"
    with staged_folder(out) as tmp:
        (tmp / "figures").mkdir()
        (tmp / "figures" / "a.png").write_text("a")
        (tmp / "report.md").write_text("r")
    assert read_manifest(out)["files"] == ["figures/a.png", "report.md"]
    with staged_folder(out / "figures", force=True) as tmp:  # e.g. a redrawn report's figures
        (tmp / "b.png").write_text("b")
    assert read_manifest(out)["files"] == ["figures/.grainpolar-output", "figures/b.png", "report.md"]
    (out / "paraview").mkdir()
    (out / "paraview" / "p.vtu").write_text("v")  # written straight in, then recorded
    (out / "mine.txt").write_text("m")  # the user's: not recorded
    from grainpolar.output import record_files

    record_files([out / "paraview", tmp_path / "elsewhere.txt"])
    assert "paraview/p.vtu" in read_manifest(out)["files"]
    with pytest.raises(OutputError, match=r"1 file\(s\) that grainpolar did not write \(mine\.txt\)"):
        check_output_dir(out, force=True)
    (out / "mine.txt").unlink()
    with staged_folder(out, force=True) as tmp:
        (tmp / "new.txt").write_text("n")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_user_folder_inside_a_grainpolar_folder_is_not_grainpolars(tmp_path):
    out = tmp_path / "out"
    with staged_folder(out) as tmp:
        (tmp / "a.txt").write_text("a")
    (out / "mine").mkdir()
    (out / "mine" / "x.txt").write_text("x")
    with pytest.raises(OutputError, match="no .grainpolar-output manifest"):
        check_output_dir(out / "mine", force=True)


# ====================================================== 2. signals
@posix_only
def test_sighup_during_the_write_keeps_the_old_results(folder, capsys, monkeypatch):
    case = write(folder, HEAD + PRESSURE)
    out = folder / "out"
    write_previous(case, out)
    before = snapshot(out)
    real = results_mod.write_particles_csv

    def hangup(path, packing, result):
        real(path, packing, result)
        with open(path, "a") as fh:
            fh.write("1,2,")  # half a row
        os.kill(os.getpid(), signal.SIGHUP)

    monkeypatch.setattr(results_mod, "write_particles_csv", hangup)
    previous = signal.getsignal(signal.SIGHUP)
    code, stdout, err = run(capsys, "run", case, "--out", out, "--force")
    assert code == 128 + signal.SIGHUP == 129
    assert err == "grainpolar: interrupted by SIGHUP\n" and stdout == ""
    assert snapshot(out) == before
    assert sorted(p.name for p in folder.iterdir()) == ["case.toml", "out", "packing.csv"]
    assert signal.getsignal(signal.SIGHUP) is previous  # main restores the handlers


_CHILD = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from grainpolar import cli, results

    real = results.write_particles_csv

    def slow(path, packing, result):  # half a file on disk, then a long write
        real(path, packing, result)
        with open(path, "a") as fh:
            fh.write("1,2,")
        Path(sys.argv[1]).write_text("writing")
        time.sleep(60)

    results.write_particles_csv = slow
    sys.exit(cli.main(sys.argv[2:]))
""")


@posix_only
def test_sigterm_during_the_write_in_a_real_process(folder, capsys):
    case = write(folder, HEAD + PRESSURE)
    out = folder / "out"
    write_previous(case, out)
    before = snapshot(out)
    ready = folder.parent / f"{folder.name}.ready"
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(ready), "run", str(case), "--out", str(out), "--force"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not ready.exists():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the child never started writing"
            time.sleep(0.01)
        temporaries = [p.name for p in folder.iterdir() if p.name not in ("case.toml", "out", "packing.csv")]
        assert len(temporaries) == 1  # caught in the middle of the write
        assert (folder / temporaries[0] / "dem_particles.csv").read_text().endswith("1,2,")
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        proc.kill() if proc.poll() is None else None
        ready.unlink(missing_ok=True)
    assert proc.returncode == 143
    assert stderr == "grainpolar: interrupted by SIGTERM\n" and stdout == ""
    assert snapshot(out) == before
    assert sorted(p.name for p in folder.iterdir()) == ["case.toml", "out", "packing.csv"]


@posix_only
def test_signals_are_held_back_during_the_swap():
    got = []
    previous = signal.signal(signal.SIGHUP, lambda signum, frame: got.append(signum))
    try:
        with _signals_deferred():
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(0.01)
            assert got == []
        time.sleep(0.01)
        assert got == [signal.SIGHUP]
    finally:
        signal.signal(signal.SIGHUP, previous)


@posix_only
def test_a_signal_while_the_temporary_folder_is_made_leaves_nothing(tmp_path, monkeypatch):
    import grainpolar.output as output_mod

    real = output_mod.tempfile.mkdtemp

    def mkdtemp_then_signal(**kw):
        made = real(**kw)
        os.kill(os.getpid(), signal.SIGHUP)  # held back until the folder is made, then raised
        return made

    def stop(signum, frame):
        raise Interrupted(signum)

    monkeypatch.setattr(output_mod.tempfile, "mkdtemp", mkdtemp_then_signal)
    previous = signal.signal(signal.SIGHUP, stop)
    try:
        with pytest.raises(Interrupted):
            with staged_folder(tmp_path / "out"):
                pytest.fail("the block must not run")
    finally:
        signal.signal(signal.SIGHUP, previous)
    assert list(tmp_path.iterdir()) == []


def test_interrupted_is_a_keyboard_interrupt():
    exc = Interrupted(signal.SIGTERM)
    assert isinstance(exc, KeyboardInterrupt) and exc.signum == 15 and str(exc) == "interrupted by SIGTERM"


# ====================================================== 3, 7. names and parents
def test_a_250_character_output_name_works(folder, capsys):
    case = write(folder, HEAD + PRESSURE)
    out = folder / ("r" * 250)
    write_previous(case, out)
    assert (out / "dem_particles.csv").is_file()
    write_previous(case, out, force=True)
    assert sorted(p.name for p in folder.iterdir()) == ["case.toml", "packing.csv", "r" * 250]


@pytest.mark.parametrize("below", ["out", "a/b/out"])
def test_a_parent_that_is_a_file_is_named(folder, capsys, below):
    case = write(folder, HEAD + PRESSURE)
    blocker = folder / "notes.txt"
    blocker.write_text("x")
    out = blocker / below
    code, _, err = run(capsys, "run", case, "--out", out, "--quiet")
    assert code == 2
    assert one_error_line(err) == f"grainpolar: error: {out}: cannot create the output folder: {blocker} is a file, not a folder"
    assert blocker.read_text() == "x"


def test_a_filesystem_root_is_refused():
    with pytest.raises(OutputError, match="is a filesystem root"):
        check_output_dir("/", force=True)


# ====================================================== 6. memory
def test_memory_error_is_a_user_error(folder, capsys, monkeypatch):
    from grainpolar.case import METHODS

    def huge(case, packing, contacts):
        raise MemoryError("Unable to allocate 1.07 TiB for an array with shape (12000, 12000, 1000) and data type float64")

    monkeypatch.setitem(METHODS, "dem", huge)
    case = write(folder, HEAD + PRESSURE)
    code, out, err = run(capsys, "run", case, "--out", folder / "out")
    assert code == 2 and out == ""
    assert one_error_line(err) == (
        "grainpolar: error: run: out of memory: Unable to allocate 1.07 TiB for an array with shape (12000, 12000, 1000) "
        "and data type float64; the request is too large for this machine (use a smaller packing or mesh, or a "
        "smaller contact tolerance)")
    assert "internal" not in err and not (folder / "out").exists()


def test_resource_error_message(folder, capsys, monkeypatch):
    from grainpolar.case import METHODS

    def estimate(case, packing, contacts):
        raise ResourceError("contact detection (contact_tolerance = 50)", 3 * 2**40, 12 * 2**30, "lower contact_tolerance")

    monkeypatch.setitem(METHODS, "dem", estimate)
    case = write(folder, HEAD + PRESSURE)
    code, _, err = run(capsys, "run", case, "--out", folder / "out")
    assert code == 2
    assert one_error_line(err) == ("grainpolar: error: contact detection (contact_tolerance = 50): needs about 3 TiB of "
                                   "memory, 256 times the 12 GiB available; lower contact_tolerance")
    assert isinstance(ResourceError("x", 1), MemoryError)
