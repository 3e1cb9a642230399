"""How much YADE's curve moves with its own settings: each variant against a reference run.

    python benchmarks/yade_footing/sensitivity.py [REFERENCE.csv VARIANT.csv ...]

Without arguments it compares the runs shipped in this folder (see README.md):
the largest load difference over the reference's peak at the reference's
settlements, up to 0.13 (before the peaks), 0.25 and the end, and the peaks.
Prints one JSON object.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from compare import read_curve

#: reference -> variants (file stems in this folder)
RUNS = {
    "yade_curve_mu0.5_reset10": ["yade_curve_mu0.5_slow", "yade_curve_mu0.5_fine", "yade_curve_mu0.5",
                                 "yade_curve_mu0.5_stiff10", "yade_curve_mu0.5_stiff100"],
    "yade_curve_roll0.1_reset10": ["yade_curve_roll0.1_slow", "yade_curve_roll0.1", "yade_curve_roll0.1_stiff10",
                                   "yade_curve_roll0.1_stiff100"],
}


def differences(ref: dict, var: dict, limits=(0.13, 0.25, np.inf)) -> dict:
    """Largest |load difference| / reference peak at the reference's settlements up to each limit."""
    peak = float(ref["load"].max())
    out = {}
    for lim in limits:
        sel = ref["settlement"] <= lim
        d = np.abs(np.interp(ref["settlement"][sel], var["settlement"], var["load"]) - ref["load"][sel]).max() / peak
        out["up_to_end" if np.isinf(lim) else f"up_to_{lim}"] = round(float(d), 4)
    k = int(np.argmax(var["load"]))
    out["peak_load"] = round(float(var["load"][k]), 1)
    out["peak_settlement"] = round(float(var["settlement"][k]), 4)
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    runs = {Path(argv[0]).stem: [Path(a).stem for a in argv[1:]]} if argv else RUNS
    result = {}
    for ref_name, variants in runs.items():
        ref_path = HERE / f"{ref_name}.csv"
        if not ref_path.exists():
            continue
        ref = read_curve(ref_path)
        k = int(np.argmax(ref["load"]))
        entry = {"reference_peak_load": round(float(ref["load"][k]), 1),
                 "reference_peak_settlement": round(float(ref["settlement"][k]), 4)}
        for v in variants:
            path = HERE / f"{v}.csv"
            if path.exists():
                entry[v] = differences(ref, read_curve(path))
        result[ref_name] = entry
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
