"""Our side of the frictional footing comparison with YADE (issue 13, "External check"), and the comparison.

    python benchmarks/yade_footing/compare.py [--case mu0.5 roll0.1] [--steps N] [--max-iter K] [--geometry updated]
        [--stabilize S] [--reach R]

For each case it runs :func:`grainpolar.stepping.solve_steps` on the problem of
``problem.py`` (stage 1: ``Stage(law="linear")`` gravity, the law switched on
and released; stage 2: the rough rigid footing, ``N`` steps, by default as many
as YADE's increments), writes our curve to ``ours_curve_CASE.csv`` and compares
it with ``yade_curve_CASE.csv`` and ``yade_curve_CASE_stiff10.csv`` (made by
``footing_yade.py``; the second with every stiffness x 10 and the settlement / 10,
so that YADE's large-displacement geometry changes 10 times less): the largest
difference of the loads at YADE's settlements (ours interpolated linearly),
relative to YADE's peak, over the range both reached; the difference after
YADE's first increment; the peak loads and where they are (and whether ours got
past its peak); the times to the settlement our side reached (YADE's from its
per-increment times, its gravity stage included).  It prints one JSON object and writes it to
``compare_result.json``.  When our side stops early (a step that does not
converge), the JSON says so with the solver's message and compares what was reached.
With ``--geometry updated`` our side rebuilds the contacts at the moved packing after each step
(``solve_steps(geometry="updated")``, large movements as YADE's), and the files are
``ours_curve_CASE_updated.csv`` and ``compare_result_updated.json``.  With ``--stabilize S`` (> 0) our steps
are stabilized by viscous forces (``solve_steps(stabilize=S)``, so that a local loss of equilibrium is crossed
as a slow movement instead of stopping the run, as YADE's damped dynamics does) and ``_stabilized`` is added
to those names.  With ``--reach R`` (> 0, with ``--geometry updated``) the pairs within ``(1 + R)(r_i + r_j)``
are watched and the network grows as the packing moves (``ContactLaw(reach=R)``, ``grainpolar.stepping.network``),
``_reachR`` is added to the names, and the YADE run to compare with is ``footing_yade.py CASE ... COLLIDE = 1``
(``yade_curve_CASE_collide.csv``: its collider alive, making the contacts the packing closes).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import problem as P


def read_curve(path: Path) -> dict[str, np.ndarray]:
    """A curve CSV with a header row -> column name -> array."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.atleast_1d(data[name]) for name in data.dtype.names}


EARLY = 0.13  # settlement of the peak of YADE's base roll0.1 curve: the range before it


def compare_curves(s_ours, f_ours, s_yade, f_yade) -> dict:
    """Largest load difference over YADE's largest load, at YADE's settlements within the range both reached.

    Parameters
    ----------
    s_ours, f_ours : ndarray, shape (m,)
        Our settlements (increasing) [length] and loads [force/length of footing].
    s_yade, f_yade : ndarray, shape (k,)

    Returns
    -------
    dict
        ``max_diff_over_peak``, ``at_settlement``, the same up to ``EARLY``,
        ``compared_points``, ``compared_up_to``.
    """
    peak = float(np.max(np.abs(f_yade)))
    top = min(float(s_ours.max()), float(s_yade.max()))
    sel = s_yade <= top * (1 + 1e-9)
    if sel.sum() == 0 or peak == 0:
        return {"max_diff_over_peak": None, "at_settlement": None, "compared_points": 0, "compared_up_to": top}
    diff = np.abs(np.interp(s_yade[sel], s_ours, f_ours) - f_yade[sel]) / peak
    k = int(np.argmax(diff))
    early = s_yade[sel] <= EARLY
    return {"max_diff_over_peak": float(diff[k]), "at_settlement": float(s_yade[sel][k]),
            f"max_diff_over_peak_up_to_{EARLY}": float(diff[early].max()) if early.any() else None,
            "compared_points": int(sel.sum()), "compared_up_to": top}


def run_ours(case: str, steps: int, max_iter: int, rtol: float, geometry: str = "small", stabilize: float = 0.0,
             reach: float = 0.0) -> dict:
    """solve_steps on the problem; returns the footing stage's curve, the time and how it ended."""
    from dataclasses import replace

    from grainpolar.errors import GrainpolarError
    from grainpolar.laws.gaps import overlapping_pairs
    from grainpolar.stepping import solve_steps

    p = P.packing()
    c = P.contacts(p)
    rows = []
    t0 = time.perf_counter()
    error = None
    res = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            law = P.law(case) if reach == 0 else replace(P.law(case), reach=reach)
            res = solve_steps(p, c, law, P.stages(steps), rtol=rtol, max_iter=max_iter, min_contacts=P.MIN_CONTACTS,
                              progress=lambda r: rows.append(r), geometry=geometry, stabilize=stabilize)
        except (GrainpolarError, ArithmeticError, RuntimeError) as exc:  # ours may fail today: report the message
            error = f"{type(exc).__name__}: {exc}"
    seconds = time.perf_counter() - t0
    foot = [r for r in rows if r["stage"] == 1]
    s = np.array([0.0] + [r["settlement"] for r in foot])
    f = np.array([0.0] + [r["load"] for r in foot])
    out = {
        "seconds": round(seconds, 2),
        "steps_converged": len(rows),
        "footing_steps_converged": len(foot),
        "stopped": res.stopped if res is not None else error,
        "iterations_per_footing_step": (float(np.mean([r["iterations"] for r in foot])) if foot else None),
        "stabilize": stabilize,
        "viscous_force_max": max((r["viscous_force"] for r in foot), default=0.0),
        "viscous_dissipation_over_work": (foot[-1]["viscous_dissipation"] / foot[-1]["work"]) if foot and foot[-1]["work"] else 0.0,
        "removed_as_problem_py": (bool(np.array_equal(res.removed, P.removed(p, c))) if res is not None else None),
        "reach": reach, "grown_pairs": int(res.extra["grown"].shape[1]) if res is not None and "grown" in res.extra else 0,
        "overlapping_pairs_at_end": (overlapping_pairs(p, res.extra.get("network", c), res.movements, exclude=res.removed)["count"]
                                     if res is not None else None),
        "curve": (s, f),
        "rows": foot,
    }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", nargs="+", default=sorted(P.CASES), choices=sorted(P.CASES))
    ap.add_argument("--steps", type=int, default=None, help="footing steps (default: YADE's increments)")
    ap.add_argument("--max-iter", type=int, default=80)
    ap.add_argument("--rtol", type=float, default=1e-8)
    ap.add_argument("--geometry", choices=["small", "updated"], default="small",
                    help="our side's contact geometry (solve_steps(geometry=...)); 'updated' writes *_updated files")
    ap.add_argument("--stabilize", type=float, default=0.0,
                    help="our side's viscous stabilization (solve_steps(stabilize=...)); > 0 adds _stabilized to the files")
    ap.add_argument("--reach", type=float, default=0.0,
                    help="our side's watched pairs, the network growing on the updated geometry (ContactLaw(reach=...)); "
                         "> 0 adds _reachR to the files and compares with YADE's _collide run")
    ap.add_argument("--reuse", action="store_true",
                    help="compare the ours_curve_CASE.csv and the 'ours' entries of compare_result.json already here "
                         "instead of running solve_steps")
    ap.add_argument("--yade", nargs="+", default=["", "_stiff10", "_stiff100"],
                    help="suffixes of the YADE curves to compare with ('' : the base run; _stiff10: stiffness x 10, "
                         "settlement / 10, YADE's nearly small-displacement curve)")
    args = ap.parse_args(argv)
    tag_ours = (("" if args.geometry == "small" else "_updated") + ("_stabilized" if args.stabilize > 0 else "")
                + (f"_reach{args.reach:g}" if args.reach > 0 else ""))
    if args.reach > 0 and args.yade == ap.get_default("yade"):
        args.yade = ["_collide"]  # YADE making the contacts the packing closes, as the grown network does
    p_csv, p_gen = P.packing(), P.generate()
    same = bool(p_csv.n == p_gen.n and np.array_equal(p_csv.centres, p_gen.centres) and np.array_equal(p_csv.radii, p_gen.radii))
    result = {"generator_gives_packing_csv": same, "problem": {"disks": P.N, "L": P.L, "settlement": P.SETTLEMENT, "kn": P.KN, "ks": P.KS, "gt": P.GT,
                          "mu": P.MU, "unstable_out": list(P.UNSTABLE)}}
    for case in args.case:
        curves = {}
        for tag in args.yade:
            ycsv = HERE / f"yade_curve_{case}{tag}.csv"
            if ycsv.exists():
                yjson = HERE / f"yade_run_{case}{tag}.json"
                curves[tag.lstrip("_") or "base"] = (read_curve(ycsv), json.loads(yjson.read_text()) if yjson.exists() else {})
        first = next(iter(curves.values()), None)
        steps = args.steps or (len(first[0]["settlement"]) - 1 if first is not None else 50)
        if args.reuse:
            ours = json.loads((HERE / f"compare_result{tag_ours}.json").read_text())[case]["ours"]
            prev = read_curve(HERE / f"ours_curve_{case}{tag_ours}.csv")
            s, f = prev["settlement"], prev["load"]
        else:
            ours = run_ours(case, steps, args.max_iter, args.rtol, args.geometry, args.stabilize, args.reach)
            s, f = ours.pop("curve")
            foot = ours.pop("rows")
        if not args.reuse:
            np.savetxt(
                HERE / f"ours_curve_{case}{tag_ours}.csv",
                np.column_stack([s, f, [0] + [r["iterations"] for r in foot], [0] + [r["sliding"] for r in foot],
                                 [0] + [r["open"] for r in foot], [0] + [r["rolling"] for r in foot]]),
                delimiter=",", header="settlement,load,iterations,sliding,open,rolling", comments="",
                fmt=["%.10e", "%.10e", "%d", "%d", "%d", "%d"])
        k_o = int(np.argmax(f))
        entry = {"ours": ours, "ours_peak_load": float(f[k_o]), "ours_peak_settlement": float(s[k_o]),
                 "ours_passed_peak": bool(k_o < len(f) - 1 and f[-1] < f[k_o]), "ours_reached_settlement": float(s[-1])}
        for name, (yade, yinfo) in curves.items():
            k = int(np.argmax(yade["load"]))
            y = {"stiffness_scale": yinfo.get("stiffness_scale", 1.0), "peak_load": float(yade["load"][k]),
                 "peak_settlement": float(yade["settlement"][k]), "seconds_total": yinfo.get("seconds_total"),
                 "time_steps": yinfo.get("time_steps")}
            y["comparison"] = compare_curves(s, f, yade["settlement"], yade["load"]) if len(s) > 1 else None
            if len(s) > 1 and len(yade["settlement"]) > 1:
                s1, f1 = float(yade["settlement"][1]), float(yade["load"][1])
                if s1 <= s[-1]:
                    y["first_increment_diff_over_peak"] = float((np.interp(s1, s, f) - f1) / y["peak_load"])
            if "seconds" in yade and yinfo.get("seconds_gravity") is not None and len(s) > 1:
                # YADE's time to the settlement our side reached (its gravity stage included), against ours
                reach = yade["settlement"] <= s[-1] * (1 + 1e-9)
                t_y = float(yinfo["seconds_gravity"] + yade["seconds"][reach].sum())
                y["seconds_to_same_settlement"] = round(t_y, 2)
                y["over_ours_time"] = round(t_y / max(ours["seconds"], 1e-9), 2)
            entry[f"yade_{name}"] = y
        if not curves:
            entry["yade"] = f"no yade_curve_{case}*.csv: run footing_yade.py {case} first"
        result[case] = entry
    result["geometry"] = args.geometry
    result["stabilize"] = args.stabilize
    result["reach"] = args.reach
    text = json.dumps(result, indent=1)
    (HERE / f"compare_result{tag_ours}.json").write_text(text + "\n")
    print(text)
    for case in args.case:
        plot_curves(case)
    return 0


def plot_curves(case: str) -> Path | None:
    """``compare_CASE.png``: YADE's curves (x1 stiffness, its geometry moving; x100) and ours (small, updated)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = [(f"yade_curve_{case}.csv", "YADE, x1 stiffness (its geometry moving)", "k", "-"),
             (f"yade_curve_{case}_stiff100.csv", "YADE, x100 stiffness (small movements; scaled back)", "0.5", "-"),
             (f"ours_curve_{case}.csv", "grainpolar, small geometry", "tab:blue", "--"),
             (f"ours_curve_{case}_updated.csv", "grainpolar, updated geometry", "tab:red", "--"),
             (f"ours_curve_{case}_updated_stabilized.csv", "grainpolar, updated geometry, stabilized", "tab:green", "-."),
             (f"yade_curve_{case}_collide.csv", "YADE, x1 stiffness, making new contacts", "tab:purple", "-"),
             (f"ours_curve_{case}_updated_stabilized_reach0.5.csv",
              "grainpolar, updated, stabilized, network growing", "tab:orange", "-.")]
    stab = HERE / "compare_result_updated_stabilized.json"
    if stab.exists():  # the dashpots' s of the stabilized run in its label
        s_stab = json.loads(stab.read_text()).get("stabilize")
        if s_stab:
            lines[4] = (lines[4][0], f"{lines[4][1]} (s = {s_stab:g})", *lines[4][2:])
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    drawn = 0
    for name, label, colour, style in lines:
        if (HERE / name).exists():
            c = read_curve(HERE / name)
            if c["settlement"].size > 1:
                ax.plot(c["settlement"], c["load"], style, color=colour, label=label)
                drawn += 1
    if not drawn:
        plt.close(fig)
        return None
    ax.set_xlabel("footing settlement [length]")
    ax.set_ylabel("footing load [force / length]")
    ax.set_title(f"Strip footing on 289 disks, case {case}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    out = HERE / f"compare_{case}.png"
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


if __name__ == "__main__":
    sys.exit(main())
