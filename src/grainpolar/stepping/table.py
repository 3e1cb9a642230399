"""The per-step table of an incremental solution and its CSV writer."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import OutputError

__all__ = ["COLUMNS", "StepTable", "write_steps_csv"]

#: columns of the table, in order: (name, unit / meaning)
COLUMNS = (
    ("step", "converged step, counted over all stages (cut steps count once each)"),
    ("stage", "stage index (0-based)"),
    ("load_factor", "load factor of the stage's loads"),
    ("settlement", "footing settlement since the first footing stage, or load-weighted movement along the stage's loads [length]"),
    ("load", "footing reaction pushing in, or resultant of the stage's applied loads [force]"),
    ("iterations", "Newton iterations (linear solves) of the step"),
    ("residual", "out-of-balance force / load scale at convergence"),
    ("sliding", "contacts sliding"),
    ("open", "contacts open (of the packing's contacts; watched pairs are not counted)"),
    ("rolling", "contacts rolling on their limit"),
    ("twisting", "contacts twisting on their limit (3D)"),
    ("cuts", "times the step was halved before it converged"),
    ("new_contacts", "watched pairs in contact (their gap closed; 0 without a reach)"),
    ("detached", "particles detached so far (no static equilibrium on their contacts), cumulative"),
    ("work", "work of the loads and prescribed movements, cumulative [force*length]"),
    ("stored_energy", "elastic energy in the contacts [force*length]"),
    ("dissipated_energy", "friction + rolling + twisting + opening + viscous, cumulative [force*length]"),
    ("friction_dissipation", "cumulative [force*length]"),
    ("rolling_dissipation", "cumulative [force*length]"),
    ("twisting_dissipation", "cumulative [force*length]"),
    ("opening_loss", "energy released by contacts that opened, and the trapezoidal rule's error where a step crossed u_n = 0, cumulative [force*length]"),
    ("viscous_dissipation", "work of the contacts' dashpots on a stabilized path (``stabilize``; 0 without), cumulative [force*length]"),
    ("viscous_force", "the dashpots' force left at the free DOFs at the step's end / load scale: how far a stabilized step is from static equilibrium (0 without)"),
    ("seconds", "wall time of the step [s]"),
)

_INT = {"step", "stage", "iterations", "sliding", "open", "rolling", "twisting", "cuts", "new_contacts", "detached"}


@dataclass
class StepTable:
    """One row per converged step; ``table["load"]`` gives a column as an array."""

    rows: list = field(default_factory=list)

    def append(self, **row) -> None:
        missing = [c for c, _ in COLUMNS if c not in row]
        if missing:
            msg = f"step table row misses {missing}"
            raise ValueError(msg)
        self.rows.append(row)

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in dict(COLUMNS):
            msg = f"no column {name!r}; expected one of {[c for c, _ in COLUMNS]}"
            raise KeyError(msg)
        return np.array([r[name] for r in self.rows], dtype=np.int64 if name in _INT else float)

    def as_dict(self) -> dict[str, np.ndarray]:
        """All columns as arrays."""
        return {c: self[c] for c, _ in COLUMNS}


def write_steps_csv(folder, table: StepTable, method: str = "dem") -> Path:
    """Write ``<folder>/<method>_steps.csv`` (a header row, then one row per step).

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    OutputError
        When the file cannot be written.
    """
    path = Path(folder) / f"{method}_steps.csv"
    names = [c for c, _ in COLUMNS]
    try:
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for r in table.rows:
                w.writerow([int(r[c]) if c in _INT else repr(float(r[c])) for c in names])
    except OSError as exc:
        msg = f"cannot write {path}: {exc.strerror or exc}"
        raise OutputError(msg) from exc
    return path
