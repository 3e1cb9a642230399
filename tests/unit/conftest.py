"""Fixtures shared by the unit tests."""

import shutil

import pytest

from casefiles import DATA


@pytest.fixture
def folder(tmp_path):
    """A temporary folder holding the strip reference's packing.csv."""
    shutil.copy(DATA / "packing.csv", tmp_path / "packing.csv")
    return tmp_path
