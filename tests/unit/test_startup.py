"""Start-up: ``import grainpolar.cli`` (what ``grainpolar --help`` runs) imports no heavy library (issue 16, item 2)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("numpy", "scipy", "matplotlib", "meshio", "pyamg", "pydantic", "tqdm", "pyarrow", "cholespy", "numba")


def _imported(code: str) -> list[str]:
    """Top-level packages of HEAVY imported by running ``code`` in a fresh interpreter."""
    probe = code + f"\nimport sys, json\nprint(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}} & {set(HEAVY)!r})))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_cli_is_light():
    assert _imported("import grainpolar.cli") == []


def test_help_imports_nothing_heavy():
    code = "from grainpolar.cli import main\nimport contextlib, io\nwith contextlib.redirect_stdout(io.StringIO()):\n    main(['--help'])"
    assert _imported(code) == []


def test_lazy_names_still_work():
    import grainpolar as gp

    assert gp.Packing.__name__ == "Packing" and gp.io.read_packing is not None
    from grainpolar import solve_dem, solve_mfem  # noqa: F401  (from-imports go through __getattr__)

    assert {"Packing", "io", "mfem", "solve_dem"} <= set(dir(gp))
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        gp.nonsense  # noqa: B018


def test_submodules_are_attributes_as_before_the_lazy_names():
    """``gp.generate``, ``gp.stepping``, ... in a fresh interpreter (they were attributes once the package had
    imported them eagerly; the lazy package raised AttributeError for them until something imported them)."""
    code = ("import grainpolar as gp\nassert gp.generate.hexagonal_lattice and gp.stepping.Stage and gp.laws.ContactLaw"
            "\nassert gp.errors.ParameterError")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
