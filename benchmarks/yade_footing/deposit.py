"""The deposited strip footing of ``benchmarks/stepping_footing_scale.py`` as a YADE problem folder (run by hand).

    python benchmarks/yade_footing/deposit.py N FOLDER        # FOLDER/packing.csv, FOLDER/problem.json
    yade -nx -j1 benchmarks/yade_footing/footing_yade.py roll0.1 INCREMENTS 0.5 1000 1e-4 1 _collide 1 1 FOLDER

``deposited_disks(N, 1.2 sqrt(N), seed=1)``, contacts at a 1 % gap, the same springs and law as
``problem.py`` (friction 0.5, no tension, rolling 0.1); bottom held (rotation too), left ``ux = 0``
and rotation 0 (the symmetry plane), right ``ux = 0``; the rough rigid footing on the top's first
eighth pushed down 2 % of the width (``packings.footing_stages``).  The particles left out are
``solve_steps``' (fewer than 2 contacts off the supports, clusters no support holds).  YADE's side
makes new contacts (COLLIDE = 1) where ours watches pairs and grows its network (reach 0.5).
"""
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import packings

import grainpolar as gp
from grainpolar.generate import deposited_disks
from grainpolar.stepping.solve import _removed


def write(n: int, folder: Path) -> dict:
    width = 1.2 * np.sqrt(n)
    p = deposited_disks(n, width, seed=1)
    c = gp.detect_contacts(p, 0.01)
    stages = packings.footing_stages(width, 20)
    drop = _removed(p, c, stages, 0.05, 2)
    keep_c = ~drop[c.i] & ~drop[c.j]
    sup = stages[0].supports
    rows = {name: s.rows(p, 0.05) for name, s in zip(("bottom", "left", "right"), sup)}
    data = {
        "n": int(p.n), "ids": p.ids.tolist(),
        "contacts": np.column_stack([c.i[keep_c], c.j[keep_c]]).tolist(),
        **{k: v.tolist() for k, v in rows.items()},
        "rotation_held": np.union1d(rows["bottom"], rows["left"]).tolist(),
        "footing": stages[1].footing.rows(p).tolist(),
        "removed": np.flatnonzero(drop).tolist(),
        "settlement": float(stages[1].footing.settlement),
    }
    folder.mkdir(parents=True, exist_ok=True)
    np.savetxt(folder / "packing.csv", np.column_stack([p.centres, p.radii]), fmt="%.17g", delimiter=",",
               header="x,y,r", comments="")
    (folder / "problem.json").write_text(json.dumps(data) + "\n")
    return data


if __name__ == "__main__":
    d = write(int(sys.argv[1]), Path(sys.argv[2]))
    print(f"{d['n']} disks, {len(d['contacts'])} contacts kept, {len(d['removed'])} removed, footing "
          f"{len(d['footing'])} particles, settlement {d['settlement']:.4g}")
