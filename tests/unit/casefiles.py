"""Shared material of the case-file and CLI tests: the strip case's head and a writer."""

from __future__ import annotations

from pathlib import Path

DATA = Path(__file__).resolve().parents[1] / "data" / "yade_strip_small"

HEAD = """\
[packing]
file = "packing.csv"
box = [0.0, 0.0, 5.0, 4.5]

[springs]
kn = 1000.0
ks = 400.0
gt = 100.0

[[support]]
side = "bottom"
ux = 0.0
uy = 0.0

[[support]]
side = "left"
ux = 0.0
"""


# a strip load on the top from x = 0.05 (the strip case's first surface particle covers it)
PRESSURE = """
[[load]]
kind = "pressure"
side = "top"
from = 0.05
to = 1.33
value = 75.0
"""


def write(folder: Path, text: str, name: str = "case.toml") -> Path:
    """Write a case file into ``folder``."""
    p = folder / name
    p.write_text(text, encoding="utf-8")
    return p
