"""File formats: packings (CSV, YADE text, LAMMPS dump) and contact lists.

Public functions::

    read_packing(path, format=None, dim=None, box=None, overlap_threshold=0.05) -> Packing
    write_packing(path, packing, format=None)
    read_contact_list(path, n_particles) -> (i, j)
    write_contact_list(path, i, j)
    check_overlaps(packing, threshold=0.05) -> (worst, i, j)
    register_format(name, extensions, reader, writer)

The format follows from the file suffix (``.csv`` -> csv, ``.txt``/``.yade``
-> yade, ``.dump``/``.lammpstrj``/``.lmp`` -> lammps) or is named with
``format=``.  Every problem with a file is an
:class:`~grainpolar.errors.InputFileError` naming the file, the line and what
was expected versus found; large overlaps give an :class:`OverlapWarning`.
"""

from .registry import (
    FileFormat,
    OverlapWarning,
    check_overlaps,
    format_for,
    known_formats,
    read_packing,
    register_format,
    write_packing,
)
from .csv import read_csv, write_csv  # noqa: E402  (registers "csv")
from .yade import read_yade, write_yade  # noqa: E402  (registers "yade")
from .lammps import read_lammps, write_lammps  # noqa: E402  (registers "lammps")
from .contacts_file import read_contact_list, write_contact_list  # noqa: E402

__all__ = [
    "FileFormat",
    "OverlapWarning",
    "check_overlaps",
    "format_for",
    "known_formats",
    "read_packing",
    "register_format",
    "write_packing",
    "read_csv",
    "write_csv",
    "read_yade",
    "write_yade",
    "read_lammps",
    "write_lammps",
    "read_contact_list",
    "write_contact_list",
]
