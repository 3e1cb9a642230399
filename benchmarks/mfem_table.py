"""Settlement and energy of MFEM against mesh size and order, next to the DEM.

On the chang-ma packing (276 disks): (a) the paper's problem (nodal supports,
eqn-59 pressure on the mesh edge) and (b) the same problem posed on the
particles (the DEM's supported particles constrained, the DEM's envelope
forces as point loads), where the interpolated kinematics is a Ritz
approximation of the DEM and its energy can never exceed the DEM's.  Each
order stops at the first mesh whose elements are rank-deficient.

Prints JSON (a list of rows); ``--markdown`` prints tables instead.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile

from grainpolar.boundary import PointLoad
from grainpolar.dem import solve_dem
from grainpolar.errors import MeshError, SingularSystemError
from grainpolar.examples import chang_ma
from grainpolar.mfem import structured_mesh
from grainpolar.mfem.method import solve_mfem


def rows():
    with tempfile.TemporaryDirectory() as tmp:
        res = chang_ma.solve(chang_ma.make_packing(), tmp, methods=("dem",))
    case, P, C = res.case, res.packing, res.contacts
    S, sup, loads = case.springs(P), case.supports(P), case.loads(P)
    ref = res.settlements["dem"].row
    r_env, f_env = loads[0].forces(P)
    point = [PointLoad(r_env, {"fy": f_env[:, 1]})]
    dem = {"pressure": solve_dem(P, C, S, sup, loads), "point": solve_dem(P, C, S, sup, point)}
    out = []
    for problem, mode, ld in (("paper", "nodes", loads), ("particles", "particles", point)):
        d = dem["pressure" if problem == "paper" else "point"]
        out.append({"problem": problem, "method": "DEM", "settlement": float(-d.movements[ref, 1]),
                    "energy": d.energy, "dofs": d.dofs})
        for kin in ("affine", "interpolated"):
            for order in (1, 2, 3):
                for n in range(1, 13):
                    mesh = structured_mesh(P.extent, (n, n), order)
                    row = {"problem": problem, "method": f"MFEM {kin}", "order": order, "elements": f"{n}x{n}"}
                    try:
                        r = solve_mfem(P, C, S, mesh, sup, ld, side_tolerance=case.side_tolerance,
                                       kinematics=kin, support_mode=mode)
                    except (MeshError, SingularSystemError) as exc:
                        if n == 1:
                            continue  # too coarse for the particle supports: try a finer mesh
                        row["stopped"] = str(exc).split(":")[0][:80]
                        out.append(row)
                        break
                    row.update(settlement=float(-r.movements[ref, 1]), energy=r.energy, dofs=r.dofs,
                               ratio_to_dem=float(-r.movements[ref, 1]) / float(-d.movements[ref, 1]),
                               energy_below_dem=bool(r.energy <= d.energy * (1 + 1e-12)))
                    out.append(row)
    return out


def markdown(data):
    lines = []
    for problem in ("paper", "particles"):
        lines += [f"\n### {problem}\n", "| method | order | elements | DOFs | settlement [in] | / DEM | energy [lb in] | energy <= DEM |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in data:
            if r["problem"] != problem:
                continue
            if "stopped" in r:
                lines.append(f"| {r['method']} | {r['order']} | {r['elements']} | rank-deficient: stop | | | | |")
                continue
            lines.append(f"| {r['method']} | {r.get('order', '')} | {r.get('elements', '')} | {r['dofs']} | "
                         f"{r['settlement']:.4f} | {r.get('ratio_to_dem', 1.0):.3f} | {r['energy']:.3f} | "
                         f"{r.get('energy_below_dem', '')} |")
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markdown", action="store_true")
    a = ap.parse_args()
    data = rows()
    print(markdown(data) if a.markdown else json.dumps(data, indent=1))
    sys.exit(0)
