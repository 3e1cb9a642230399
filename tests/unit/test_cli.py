"""The command line: exit codes, one-line errors, output folders, tensor and info."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from grainpolar import cli
from grainpolar import results as results_mod

from casefiles import HEAD, PRESSURE, write  # noqa: E402


def run(capsys, *argv):
    argv = [str(a) for a in argv]
    if argv[:1] == ["run"]:  # these tests are about exit codes and folders: the report has its own tests
        argv.append("--no-report")
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("grainpolar: error: "), err
    return lines[0]


# ============================================================ run: errors
ERROR_MODES = {
    "syntax error": (HEAD + "\n[solve]\nrtol = = 1\n", ["TOML syntax error", "line 20, column 8"]),
    "unknown key": (HEAD.replace("kn = 1000.0", "kn = 1000.0\nknn = 3.0"), ["unknown key 'knn'", "[springs]", "did you mean 'kn'"]),
    "wrong type": (HEAD.replace("kn = 1000.0", 'kn = "stiff"'), ["springs.kn", "expected a number", "'stiff'"]),
    "missing key": (HEAD.replace("ks = 400.0\n", ""), ["springs.ks", "missing required key"]),
    "missing table": (HEAD.split("[springs]")[0], ["springs", "missing required table", "kn, ks"]),
    "kn <= 0": (HEAD.replace("kn = 1000.0", "kn = 0.0"), ["springs.kn", "> 0", "0.0"]),
    "unknown side": (HEAD.replace('side = "left"', 'side = "lef"'), ["support[1].side", "unknown side 'lef'", "did you mean 'left'"]),
    "3D side in 2D": (HEAD.replace('side = "left"', 'side = "back"'), ["support[1].side", "'back'", "3D", "2D"]),
    "unknown DOF": (HEAD + "[[support]]\nparticles = [3]\nuu = 0.0\n", ["unknown key 'uu'", "support[2]", "not a DOF"]),
    "DOF of the other dimension": (HEAD + "[[support]]\nparticles = [3]\nuz = 0.0\n", ["support[2].uz", "DOF 'uz'", "ux, uy, rot"]),
    "unknown load component": (HEAD + '[[load]]\nkind = "force"\nparticles = [3]\nfz = 1.0\n', ["load[0].fz", "fx, fy, m"]),
    "list length": (HEAD + '[[load]]\nkind = "force"\nparticles = [3, 4]\nfy = [1.0, 2.0, 3.0]\n', ["load[0].fy", "2 (one per particle)", "found 3"]),
    "row out of range": (HEAD + '[[load]]\nkind = "force"\nparticles = [3, 500]\nfy = 1.0\n', ["load[0].particles", "500", "0..158"]),
    "interval outside side": (
        HEAD + '[[load]]\nkind = "pressure"\nside = "top"\nfrom = 1.0\nto = 7.0\nvalue = 1.0\n',
        ["load[0]", "outside side 'top'", "[0, 5]"],
    ),
    "interval reversed": (HEAD + PRESSURE.replace("to = 1.33", "to = 0.01"), ["load[0]", "from < to"]),
    "support on a side with no particles": (
        HEAD.replace("box = [0.0, 0.0, 5.0, 4.5]", "box = [0.0, 0.0, 9.0, 9.0]") + '[[support]]\nside = "right"\nuy = 0.0\n',
        ["support[2].side", "no particle lies on side 'right'"],
    ),
    "load on a side with no particles": (
        HEAD.replace("box = [0.0, 0.0, 5.0, 4.5]", "box = [0.0, 0.0, 9.0, 9.0]")
        + '[[load]]\nkind = "pressure"\nside = "top"\nfrom = 6.0\nto = 8.0\nvalue = 1.0\n',
        ["load[0]", "no particle lies under", "'top'"],
    ),
    "bad mesh sizes": (HEAD + "[mfem]\nelements = [3, -1]\n", ["mfem.elements[1]", "> 0", "-1"]),
    "mesh sizes of the other dimension": (HEAD + "[mfem]\nelements = [3, 3, 3]\n", ["mfem.elements", "expected 2", "found 3"]),
    "unknown method": (HEAD + '[solve]\nmethods = ["dme"]\n', ["unknown method 'dme'", "known methods: dem", "did you mean 'dem'"]),
    "missing packing file": (HEAD.replace('file = "packing.csv"', 'file = "nope.csv"'), ["packing.file", "file not found", "nope.csv"]),
}


@pytest.mark.parametrize("mode", list(ERROR_MODES))
def test_case_file_error_modes(folder, capsys, mode):
    text, words = ERROR_MODES[mode]
    code, out, err = run(capsys, "run", write(folder, text), "--out", folder / "out", "--quiet")
    assert code == 2
    line = one_error_line(err)
    for w in words:
        assert w in line, (w, line)
    assert out == ""
    assert not (folder / "out").exists()  # nothing written


def test_missing_case_file_and_usage_errors(folder, capsys):
    code, _, err = run(capsys, "run", folder / "absent.toml")
    assert code == 2 and "case file not found" in one_error_line(err)
    code, _, err = run(capsys, "frobnicate")
    assert code == 2 and "invalid choice" in err
    code, out, _ = run(capsys, "--help")
    assert code == 0 and "run" in out and "tensor" in out


def test_unknown_method_option(folder, capsys):
    case = write(folder, HEAD + PRESSURE)
    code, _, err = run(capsys, "run", case, "--methods", "dem,mfme", "--out", folder / "out")
    assert code == 2
    assert "unknown method 'mfme'" in one_error_line(err)


# ============================================================ run: success
def test_run_prints_table_and_writes(folder, capsys):
    case = write(folder, HEAD + PRESSURE)
    code, out, err = run(capsys, "run", case, "--out", folder / "out")
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0].split() == ["method", "settlement", "residual", "seconds", "dofs"]
    row = lines[2].split()
    assert row[0] == "dem" and float(row[1]) > 0 and float(row[2]) < 1e-10
    s = json.loads((folder / "out" / "summary.json").read_text())
    assert float(row[1]) == pytest.approx(s["results"]["dem"]["settlement"], rel=1e-5)
    assert "error" not in err


def test_run_quiet_prints_nothing_and_default_output_dir(folder, capsys):
    case = write(folder, HEAD + PRESSURE + '[output]\ndir = "res"\n')
    code, out, err = run(capsys, "run", case, "--quiet")
    assert code == 0 and out == "" and err == ""
    assert (folder / "res" / "dem_particles.csv").is_file()


def test_existing_output_folder_needs_force(folder, capsys):
    case = write(folder, HEAD + PRESSURE)
    out = folder / "out"
    assert run(capsys, "run", case, "--out", out, "--quiet")[0] == 0  # --force replaces only grainpolar's folders
    (out / "summary.json").write_text("old")
    code, _, err = run(capsys, "run", case, "--out", out, "--quiet")
    assert code == 2
    assert "not empty" in one_error_line(err) and "--force" in err
    assert (out / "summary.json").read_text() == "old"
    code, _, err = run(capsys, "run", case, "--out", out, "--quiet", "--force")
    assert code == 0, err
    assert (out / "summary.json").read_text() != "old"
    assert sorted(p.name for p in out.iterdir()) == [".grainpolar-output", "case.toml", "dem_particles.csv", "summary.json"]
    assert sorted(p.name for p in folder.iterdir()) == ["case.toml", "out", "packing.csv"]


@pytest.mark.parametrize("exc, code", [(KeyboardInterrupt, 130), (RuntimeError, 1)])
def test_interrupted_write_leaves_old_results(folder, capsys, monkeypatch, exc, code):
    case = write(folder, HEAD + PRESSURE)
    out = folder / "out"
    assert run(capsys, "run", case, "--out", out, "--quiet")[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real = results_mod.write_particles_csv

    def broken(path, packing, result):
        real(path, packing, result)
        with open(path, "a") as fh:
            fh.write("1,2,")  # half a row
        raise exc("stop")

    monkeypatch.setattr(results_mod, "write_particles_csv", broken)
    got, stdout, err = run(capsys, "run", case, "--out", out, "--force")
    assert got == code
    if exc is KeyboardInterrupt:
        assert "interrupted" in err
    else:
        assert "internal error: RuntimeError: stop" in err and "--debug" in err
    assert stdout == ""
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # the old results, untouched
    assert sorted(p.name for p in folder.iterdir()) == ["case.toml", "out", "packing.csv"]  # no temporary folders
    # a first run that is interrupted leaves no output folder at all
    got, _, _ = run(capsys, "run", case, "--out", folder / "fresh", "--quiet")
    assert got == code and not (folder / "fresh").exists()


def test_interrupt_during_solve(folder, capsys, monkeypatch):
    from grainpolar.case import METHODS

    def stop(case, packing, contacts):
        raise KeyboardInterrupt

    monkeypatch.setitem(METHODS, "dem", stop)
    case = write(folder, HEAD + PRESSURE)
    code, out, err = run(capsys, "run", case, "--out", folder / "out")
    assert code == 130 and "interrupted" in err and out == ""
    assert not (folder / "out").exists()


def test_progress_bar_on_a_terminal(folder, capsys, monkeypatch):
    monkeypatch.setattr(cli, "_isatty", lambda stream: True)
    case = write(folder, HEAD + PRESSURE)
    code, out, err = run(capsys, "run", case, "--out", folder / "out")
    assert code == 0
    # tqdm drew on stderr: read packing, contacts, solve dem, write results
    assert "read packing" in err and "solve dem" in err and "write results" in err and "4/4" in err
    code, out, err = run(capsys, "run", case, "--out", folder / "out2", "--quiet")
    assert code == 0 and err == ""  # --quiet: no bar


def test_debug_reraises(folder, capsys, monkeypatch):
    case = write(folder, HEAD.replace("kn = 1000.0", "kn = -1.0"))
    from grainpolar.errors import CaseError

    with pytest.raises(CaseError):
        cli.main(["run", str(case), "--debug"])
    with pytest.raises(CaseError):
        cli.main(["--debug", "run", str(case)])


def test_warnings_are_one_line(folder, capsys):
    with open(folder / "packing.csv", "a") as fh:
        fh.write("10.0,10.0,0.1\n")  # a rattler, far from the others
    case = write(folder, HEAD.replace("box = [0.0, 0.0, 5.0, 4.5]\n", "") + PRESSURE)
    code, _, err = run(capsys, "run", case, "--out", folder / "out", "--quiet")
    assert code == 0, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("grainpolar: warning: ") and "rattler" in lines[0], err
    assert "Warning" not in err  # not Python's format (file:line: RattlerWarning: ...)
    s = json.loads((folder / "out" / "summary.json").read_text())
    assert s["results"]["dem"]["removed_particles"] == 1 and s["results"]["dem"]["removed_ids"] == [159]


# ================================================================ tensor
R = 0.5


def hexagonal(nx: int, ny: int) -> np.ndarray:
    rows = []
    for j in range(ny):
        for i in range(nx):
            rows.append((2 * R * i + R * (j % 2), np.sqrt(3.0) * R * j))
    return np.asarray(rows)


def write_packing_csv(path: Path, centres: np.ndarray, radii) -> None:
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (centres.shape[0],))
    cols = ["x", "y", "z"][: centres.shape[1]] + ["r"]
    np.savetxt(path, np.column_stack([centres, radii]), delimiter=",", header=",".join(cols), comments="", fmt="%.17g")


def expected_tensor_2d(x: np.ndarray, kn: float, ks: float, gt: float, V: float) -> np.ndarray:
    """A of equal disks of radius R from the contact geometry, by hand.

    For equal radii the neighbour's contact vector is ``-R n``, so (eqns 21, 36)
    ``a_(ji)(lk) = (1/V) sum_c l_j l_l K_ik``, ``c_(j3)(l3) = (1/V) sum_c l_j l_l (g_t + k_s R^2)``
    and the coupling b cancels between the two incidences of each contact.
    """
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    i, j = np.nonzero(np.triu(d <= 2 * R * (1 + 1e-6), 1))
    A = np.zeros((6, 6))
    for a, b in zip(i, j):
        lv = x[b] - x[a]
        n = lv / np.linalg.norm(lv)
        s = np.array([-n[1], n[0]])
        K = kn * np.outer(n, n) + ks * np.outer(s, s)
        for jj in range(2):
            for ll in range(2):
                for ii in range(2):
                    for kk in range(2):
                        A[2 * jj + ii, 2 * ll + kk] += lv[jj] * lv[ll] * K[ii, kk]
                A[4 + jj, 4 + ll] += lv[jj] * lv[ll] * (gt + ks * R**2)
    return A / V


def test_expected_tensor_matches_closed_form_of_a_full_hexagonal_star():
    """The hand formula, for one particle with its six neighbours, gives the paper's closed form."""
    kn, ks, gt = 1000.0, 400.0, 100.0
    ang = np.arange(6) * np.pi / 3
    star = np.vstack([[0.0, 0.0], 2 * R * np.column_stack([np.cos(ang), np.sin(ang)])])
    Va = 2 * np.sqrt(3.0) * R**2  # hexagonal cell of one particle
    # only the centre's six contacts, each seen from the centre (weight 1/2 per incidence)
    A = expected_tensor_2d(star, kn, ks, gt, 2 * Va)
    A -= expected_tensor_2d(star[1:], kn, ks, gt, 2 * Va)  # drop the rim-rim contacts
    dlt = np.eye(2)
    a = np.zeros((6, 6))
    for j in range(2):
        for i in range(2):
            for l in range(2):
                for k in range(2):
                    sym = dlt[i, k] * dlt[j, l] + dlt[i, j] * dlt[k, l] + dlt[i, l] * dlt[j, k]
                    a[2 * j + i, 2 * l + k] = (0.75 * (kn - ks) * sym + 3 * ks * dlt[i, k] * dlt[j, l]) / np.sqrt(3.0)
    a[4:, 4:] = np.sqrt(3.0) * (gt + ks * R**2) * dlt
    np.testing.assert_allclose(A, a, atol=1e-9 * np.abs(a).max())


def test_tensor_json_on_hexagonal_lattice(tmp_path, capsys):
    kn, ks, gt = 1000.0, 400.0, 100.0
    x = hexagonal(7, 6)
    path = tmp_path / "hex.csv"
    write_packing_csv(path, x, R)
    box = [-R, -R, x[:, 0].max() + R + 0.25, x[:, 1].max() + R + 0.1]
    V = (box[2] - box[0]) * (box[3] - box[1])
    code, out, err = run(capsys, "tensor", path, "--kn", kn, "--ks", ks, "--gt", gt, "--box", *box, "--json")
    assert code == 0, err
    got = json.loads(out)
    assert got["dim"] == 2
    assert got["components"] == ["s11", "s12", "s21", "s22", "m13", "m23"]
    A = np.asarray(got["A"])
    expected = expected_tensor_2d(x, kn, ks, gt, V)
    np.testing.assert_allclose(A, expected, rtol=0, atol=1e-10 * np.abs(expected).max())
    assert np.abs(A[:4, 4:]).max() < 1e-9 * np.abs(A).max()  # b = 0 for equal disks


def test_tensor_gt_defaults_to_no_rotational_spring(tmp_path, capsys):
    """Without --gt the rotational spring is 0, as [springs] gt: c = sqrt(3) k_s R^2 in the bulk."""
    kn, ks = 1000.0, 400.0
    x = hexagonal(7, 6)
    path = tmp_path / "hex.csv"
    write_packing_csv(path, x, R)
    box = [-R, -R, x[:, 0].max() + R + 0.25, x[:, 1].max() + R + 0.1]
    V = (box[2] - box[0]) * (box[3] - box[1])
    code, out, err = run(capsys, "tensor", path, "--kn", kn, "--ks", ks, "--box", *box, "--json")
    assert code == 0, err
    np.testing.assert_allclose(np.asarray(json.loads(out)["A"]), expected_tensor_2d(x, kn, ks, 0.0, V),
                               rtol=0, atol=1e-10 * kn)


def test_tensor_table_and_errors(tmp_path, capsys):
    path = tmp_path / "hex.csv"
    write_packing_csv(path, hexagonal(4, 4), R)
    code, out, _ = run(capsys, "tensor", path, "--kn", 1, "--ks", 0.5, "--gt", 0.1)
    assert code == 0
    assert "s11" in out and "m23" in out and "e11" in out and "g23" in out
    code, _, err = run(capsys, "tensor", path, "--kn", 1, "--ks", 0.5, "--gt", 0.1, "--kt", 2)
    assert code == 2 and "--kt" in one_error_line(err) and "3D" in err
    code, _, err = run(capsys, "tensor", path, "--kn", -1, "--ks", 0.5, "--gt", 0.1)
    assert code == 2 and "kn" in one_error_line(err)
    code, _, err = run(capsys, "tensor", path, "--kn", 1, "--ks", 0.5, "--gt", 0.1, "--box", 0, 0, 1)
    assert code == 2 and "--box" in one_error_line(err)
    code, _, err = run(capsys, "tensor", tmp_path / "none.csv", "--kn", 1, "--ks", 0.5, "--gt", 0.1)
    assert code == 2 and "not found" in one_error_line(err)


def test_tensor_3d_cubic(tmp_path, capsys):
    g = np.arange(3) * 2 * R
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    path = tmp_path / "cubic.csv"
    write_packing_csv(path, x, R)
    kn, ks, gt = 2.0, 1.0, 0.5
    code, out, err = run(capsys, "tensor", path, "--kn", kn, "--ks", ks, "--gt", gt, "--json")
    assert code == 0, err
    got = json.loads(out)
    assert got["dim"] == 3 and len(got["components"]) == 18
    A = np.asarray(got["A"])
    # simple cubic, 3 x 18 contacts of length 2R along the axes, V = (6R)^3:
    # e_11 -> s_11: (1/V) sum over the x-contacts of l_1 l_1 kn
    V = (6 * R) ** 3
    assert A[0, 0] == pytest.approx(18 * (2 * R) ** 2 * kn / V)
    assert A[1, 1] == pytest.approx(18 * (2 * R) ** 2 * ks / V)  # e_12 -> s_12: x-contacts, shear along y


# ================================================================== info
def test_info_json(tmp_path, capsys):
    x = np.vstack([hexagonal(5, 4), [[20.0, 20.0]]])  # one rattler far away
    path = tmp_path / "hex.csv"
    write_packing_csv(path, x, R)
    code, out, err = run(capsys, "info", path, "--json")
    assert code == 0, err
    info = json.loads(out)
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    n_contacts = int(np.triu(d <= 2 * R * 1.01, 1).sum())
    assert info["n_particles"] == 21 and info["dim"] == 2
    assert info["n_contacts"] == n_contacts
    assert info["coordination"] == pytest.approx(2 * n_contacts / 21)
    assert info["rattlers"] == 1
    ext = [-R, -R, 20.0 + R, 20.0 + R]
    np.testing.assert_allclose(info["box"], ext)
    assert info["solid_fraction"] == pytest.approx(21 * np.pi * R**2 / ((ext[2] - ext[0]) * (ext[3] - ext[1])))
    assert info["radius"]["min"] == info["radius"]["max"] == R
    code, out, _ = run(capsys, "info", path)
    assert code == 0 and "coordination" in out and "rattlers" in out and "solid fraction" in out


# ================================================================== pack
def test_pack_writes_a_packing(tmp_path, capsys):
    generate = pytest.importorskip("grainpolar.generate")
    if not any(callable(getattr(generate, n, None)) for n in cli._PACK_KINDS["hexagonal"]):
        pytest.skip("generate.py has no hexagonal lattice yet")
    out = tmp_path / "hex.csv"
    code, stdout, err = run(capsys, "pack", "hexagonal", "--out", out, "--n", 6, 5, "--radius", 0.5)
    assert code == 0, err
    code, info, err = run(capsys, "info", out, "--json")
    assert code == 0, err
    info = json.loads(info)
    assert info["n_particles"] == 30 and info["radius"]["min"] == pytest.approx(0.5)


def test_pack_random_disks_reproducible(tmp_path, capsys):
    generate = pytest.importorskip("grainpolar.generate")
    if not callable(getattr(generate, "random_disks", None)):
        pytest.skip("generate.py has no random_disks yet")
    args = ["--n", 30, "--box", 0, 0, 4, 4, "--rmin", 0.3, "--rmax", 0.4, "--seed", 5, "--quiet"]
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert run(capsys, "pack", "random-disks", "--out", a, *args)[0] == 0
    assert run(capsys, "pack", "random-disks", "--out", b, *args)[0] == 0
    assert a.read_bytes() == b.read_bytes()
    code, out, err = run(capsys, "info", a, "--json")
    info = json.loads(out)
    assert info["n_particles"] == 30 and info["dim"] == 2
    assert 0.3 * 0.5 < info["radius"]["min"] <= info["radius"]["max"]  # grown or shrunk uniformly to jam
    code, _, err = run(capsys, "pack", "random-disks", "--out", a, "--n", 30)
    assert code == 2 and "--box" in one_error_line(err)
    code, _, err = run(capsys, "pack", "square", "--out", a, "--n", 3, "--seed", 1)
    assert code == 2 and "--seed" in one_error_line(err)


def test_every_argument_of_every_command_has_a_help_text():
    """``--help`` describes every option and positional argument (issue 12, item 5)."""
    import argparse

    from grainpolar.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    missing = []
    for name, p in [("grainpolar", parser), *sub.choices.items()]:
        for a in p._actions:
            if isinstance(a, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)):
                continue
            if not a.help or a.help == argparse.SUPPRESS:
                missing.append(f"{name} {'/'.join(a.option_strings) or a.dest}")
    assert not missing, missing


def test_console_exits_with_mains_code_after_the_exit_handlers(tmp_path):
    """The ``grainpolar`` entry point skips the interpreter's teardown but not the exit handlers or the output."""
    import subprocess
    import sys

    script = ("import atexit, sys; from grainpolar.cli import console; "
              "atexit.register(lambda: print('handler ran', flush=True)); "
              "sys.argv = ['grainpolar'] + sys.argv[1:]; console()")
    ok = subprocess.run([sys.executable, "-c", script, "--version"], capture_output=True, text=True)
    assert ok.returncode == 0 and "grainpolar" in ok.stdout and "handler ran" in ok.stdout
    bad = subprocess.run([sys.executable, "-c", script, "run", str(tmp_path / "missing.toml")], capture_output=True,
                         text=True)
    assert bad.returncode == 2 and "case file not found" in bad.stderr and "handler ran" in bad.stdout
