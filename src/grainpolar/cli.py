"""The ``grainpolar`` command line: a thin layer over the library.

Subcommands::

    grainpolar run CASE.toml [--out DIR] [--force] [--methods dem,...] [--no-report] [--quiet] [--debug]
    grainpolar report OUTDIR [--paraview]
    grainpolar tensor PACKING --kn KN --ks KS --gt GT [--kt --gn --gs] [--tol 0.01] [--box ...] [--periodic file|none|AXES]
                      [--relaxed] [--json]
    grainpolar pack KIND --out FILE [--n ...] [--box ...] [--radius R | --rmin A --rmax B] [--seed S]
                    [--width W [--depth D] --trials K (deposited-disks/-spheres)]
    grainpolar info PACKING [--tol 0.01] [--json]
    grainpolar example NAME [--out DIR] [--force] [--print-case]
    grainpolar stress PACKING --forces FILE [--format NAME] [--columns ROLES] [--keywords KW] [--history N]
                      [--arm half-branch|contact] [--volume cell|solid] --out DIR [--force] [--json]
    grainpolar cg SNAPSHOT [--forces FILE] [--reference SNAPSHOT0 | --movements] --width W --grid NX NY [NZ]
                  [--kernel lucy|gaussian] [--average AXES] [--nq 4] [--clip] --out DIR [--force] [--no-figures]
                  [--json]

Only this module prints.  A :class:`~grainpolar.errors.GrainpolarError`
becomes one line ``grainpolar: error: <message>`` on stderr and exit code 2;
any other exception one line ``grainpolar: internal error: ...`` and exit
code 1 (``--debug`` re-raises it with the traceback).  Library warnings are
shown as ``grainpolar: warning: ...``.  Ctrl-C exits with 130, SIGTERM and
SIGHUP are handled like it (exit 128 + signal number: 143, 129); a
MemoryError is a user's request too large for the machine (exit 2).
"""

from __future__ import annotations

import argparse
import inspect
import json
import signal
import sys
import warnings
from contextlib import contextmanager
from types import SimpleNamespace

from .errors import GrainpolarError, Interrupted, ParameterError

__all__ = ["main", "build_parser"]

PROG = "grainpolar"


# ================================================================ helpers
def _err(*parts) -> None:
    print(*parts, file=sys.stderr)


def _show_warning(message, category, filename, lineno, file=None, line=None):
    text = " ".join(str(message).split())
    print(f"{PROG}: warning: {text}", file=sys.stderr)


def _progress(total: int, quiet: bool):
    """A tqdm bar on stderr (disabled unless stderr is a terminal), or None."""
    if quiet or not _isatty(sys.stderr):
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=total, file=sys.stderr, leave=False, unit="step", bar_format="{desc:<20} {bar} {n_fmt}/{total_fmt} [{elapsed}]")


def _step_progress(bar):
    """A ``progress(label, index, total)`` callback that moves ``bar`` (None: does nothing)."""

    def progress(label, index, total):
        if bar is not None:
            bar.total = total
            bar.set_description_str(label[:40])
            bar.n = index
            bar.refresh()

    return progress


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def _fmt(v, spec=".6g") -> str:
    return "-" if v is None else format(v, spec)


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(r[k])) for r in [header] + rows) for k in range(len(header))]
    lines = ["  ".join(str(h).rjust(w) if k else str(h).ljust(w) for k, (h, w) in enumerate(zip(header, widths)))]
    lines.append("  ".join("-" * w for w in widths))
    for r in rows:
        lines.append("  ".join(str(c).rjust(w) if k else str(c).ljust(w) for k, (c, w) in enumerate(zip(r, widths))))
    return "\n".join(lines)


def _box(values):
    import numpy as np

    if values is None:
        return None
    if len(values) not in (4, 6):
        raise ParameterError(f"--box: expected 4 numbers (x0 y0 x1 y1) or 6 (x0 y0 z0 x1 y1 z1), got {len(values)}")
    return np.asarray(values, dtype=float)


def _read(path, fmt=None, box=None, periodic=None):
    from .io import read_packing

    axes = _periodic(periodic)
    packing = read_packing(path, format=fmt, box=box, periodic=axes)
    if isinstance(axes, tuple) and axes[2] and packing.dim == 2:
        from .periodic import parse_periodic

        parse_periodic(periodic, 2)  # z given for a 2D packing: the message names the axes it has
    return packing


def _periodic(arg):
    """``read_packing``'s ``periodic`` from ``--periodic``: 'file' (the file's own cell), 'none' (walls) or axes."""
    if arg is None:
        return None
    if arg.strip().lower() == "none":  # walls, asked for: no warning about a pp box
        return False
    if arg.strip().lower() == "file":
        return "file"
    from .periodic import parse_periodic

    return parse_periodic(arg, 3)


# ============================================================ subcommands
def cmd_run(args) -> int:
    from .case import case_steps, load_case, run_case
    from .parallel.mpi import launched_size
    from .results import check_output_dir, write_results, write_steps

    case = load_case(args.case)
    methods = None
    if args.methods:
        methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    distributed = launched_size() > 1  # under mpiexec: every rank solves, rank 0 writes
    if distributed:
        from .parallel.case import run_case_distributed as run_case
        from .parallel.mpi import comm_world, on_root

        comm = comm_world()
        root = comm.rank == 0
        out_dir = on_root(comm, check_output_dir, args.out if args.out is not None else case.output_dir,
                          args.force, protect=case.inputs)
    else:
        root = True
        out_dir = check_output_dir(args.out if args.out is not None else case.output_dir, args.force, protect=case.inputs)
    steps = case_steps(case, methods)
    report = not args.no_report
    n_write = len(write_steps(SimpleNamespace(results=dict.fromkeys(methods or case.methods)), report))
    bar = _progress(len(steps) + n_write, args.quiet or not root)

    def progress(label, index, total):
        if ": step " in label and not args.quiet:  # a nonlinear case: one line per converged step
            (bar.write if bar is not None else _err)(label.removeprefix("solve "))
        if bar is not None:
            bar.set_description_str(label)
            bar.n = index
            bar.refresh()

    try:
        # the report's inputs (its tensor, ...) beside the solve, in a forked process (never under MPI: no fork there)
        extra = {"report_inputs": True} if report and not distributed else {}
        result = run_case(case, methods=methods, progress=progress, **extra)
        if result is None:  # a rank other than 0 of a distributed run: rank 0 writes
            return 0
        out = write_results(result, out_dir, force=args.force, report=report,
                            progress=lambda label, k, n: progress(label, len(steps) + k, len(steps) + n))
        progress("done", len(steps) + n_write, len(steps) + n_write)
    finally:
        if bar is not None:
            bar.close()
    if not args.quiet:
        rows = []
        for name, res in result.results.items():
            rows.append([name, _fmt(result.settlement(name)), _fmt(res.residual, ".2e"), _fmt(res.seconds, ".3f"), str(res.dofs)])
        print(_table(rows, ["method", "settlement", "residual", "seconds", "dofs"]))
        for name, res in result.results.items():
            if getattr(res, "steps", None) is not None:  # a nonlinear case: its path in a line
                from .cases.outputs import stepping_summary

                info = stepping_summary(res)
                line = f"{name}: {info['steps']} steps"
                if info.get("peak_load") is not None:
                    line += f", peak load {_fmt(info['peak_load'])} at settlement {_fmt(info['settlement_at_peak'])}"
                print(line + (f"; stopped: {info['stopped']}" if info["stopped"] else ""))
        print(f"results written to {out}" + ("" if not report else f" (report: {out / 'report.html'})"))
    return 0


def cmd_report(args) -> int:
    from .report.case import render_folder
    from .report.figures import FIGURES

    bar = _progress(len(FIGURES) + 2, args.quiet)

    progress = _step_progress(bar)

    try:
        info = render_folder(args.outdir, progress=progress, paraview=args.paraview)
    finally:
        if bar is not None:
            bar.close()
    if not args.quiet:
        md, html = info["report"]
        print(f"{len(info['figures'])} figures and {html.name}, {md.name} written to {args.outdir} in "
              f"{sum(info['seconds'].values()):.1f} s")
    return 0


def cmd_tensor(args) -> int:
    from .contacts import detect_contacts
    from .micropolar import assembly_tensor, component_names
    from .springs import Springs

    packing = _read(args.packing, args.format, _box(args.box), args.periodic)
    if packing.dim == 2:
        extra = [k for k in ("kt", "gn", "gs") if getattr(args, k) is not None]
        if extra:
            raise ParameterError(f"--{extra[0]}: only for 3D packings; this packing is 2D (springs kn, ks, gt)")
    springs = Springs(kn=args.kn, ks=args.ks, gt=args.gt, kt=args.kt, gn=args.gn, gs=args.gs)
    contacts = detect_contacts(packing, args.tol)
    springs.values(contacts.n, packing.dim)  # checks the constants
    A = assembly_tensor(packing, contacts, springs)
    names = component_names(packing.dim)
    relaxed = None
    if args.relaxed:
        from .relaxed import relaxed_tensor

        relaxed = relaxed_tensor(packing, contacts, springs)
    if args.json:
        out = {"dim": packing.dim, "components": names, "A": A.tolist(), "n_particles": packing.n, "n_contacts": contacts.n}
        if relaxed is not None:
            out |= {"periodic": list(packing.periodic)} | relaxed.to_dict() | {"components": names}
        print(json.dumps(out))
        return 0
    print(f"assembly-average constitutive tensor A ({packing.dim}D, {packing.n} particles, {contacts.n} contacts)")
    print("rows: stress components, columns: strain components")
    strain = component_names(packing.dim, "strain")
    rows = [[n] + [f"{v:.6g}" for v in A[k]] for k, n in enumerate(names)]
    print(_table(rows, [""] + strain))
    if relaxed is not None:
        import math

        print(f"relaxed tensor A_relaxed (periodic fluctuations; {int(relaxed.removed.sum())} rattler/dangling "
              "particle(s) left out of the solve)")
        print(_table([[n] + [f"{v:.6g}" for v in relaxed.A_relaxed[k]] for k, n in enumerate(names)], [""] + strain))
        print("ratio A_relaxed / A (- where A is negligible: |A_ij| <= 1e-3 sqrt(A_ii A_jj))")
        ratio = [[n] + ["-" if math.isnan(v) else f"{v:.4f}" for v in relaxed.ratio[k]] for k, n in enumerate(names)]
        print(_table(ratio, [""] + strain))
        if packing.dim == 2:
            mod = relaxed.moduli()
            print("moduli: " + ", ".join(f"{q} affine {mod['affine'][q]:.6g} relaxed {mod['relaxed'][q]:.6g}"
                                         for q in ("bulk", "shear")))
    return 0


#: CLI kind -> candidate function names in grainpolar.generate
_PACK_KINDS = {
    "square": ("square_lattice", "square"),
    "hexagonal": ("hexagonal_lattice", "hexagonal", "hex_lattice"),
    "cubic": ("simple_cubic_lattice", "cubic_lattice", "cubic"),
    "fcc": ("fcc_lattice", "fcc"),
    "random-disks": ("random_disks",),
    "random-spheres": ("random_spheres",),
    "deposited-disks": ("deposited_disks",),
    "deposited-spheres": ("deposited_spheres",),
}


def _generator(kind: str):
    from . import generate

    for name in _PACK_KINDS[kind]:
        fn = getattr(generate, name, None)
        if callable(fn):
            return fn
    raise ParameterError(f"pack: kind {kind!r} is not available in this version of grainpolar.generate")


def _call_generator(fn, args, progress=None):
    """Call a generator with the options its signature accepts (and ``progress`` where it takes one)."""
    params = inspect.signature(fn).parameters
    lattice = not args.kind.startswith(("random", "deposited"))
    if args.kind.startswith("random") and (args.n is None or args.box is None):
        raise ParameterError(f"pack {args.kind}: needs --n (the particle count) and --box")
    if args.kind.startswith("deposited") and (args.n is None or args.width is None):
        raise ParameterError(f"pack {args.kind}: needs --n (the particle count) and --width")
    if lattice and args.n is None:
        raise ParameterError(f"pack {args.kind}: needs --n (counts per axis)")
    given = {}
    if args.n is not None:
        if lattice:
            counts = list(args.n)
            dim = 3 if args.kind in ("cubic", "fcc") else 2
            if len(counts) == 1:
                counts = counts * dim
            if len(counts) != dim:
                raise ParameterError(f"--n: {args.kind} takes 1 or {dim} counts, got {len(counts)}")
            for key, v in zip(("nx", "ny", "nz"), counts):
                given[key] = v
            given["n"] = counts[0] if len(set(counts)) == 1 else tuple(counts)
            given["shape"] = tuple(counts)
        else:
            if len(args.n) != 1:
                raise ParameterError(f"--n: {args.kind} takes one count, got {len(args.n)}")
            given["n"] = args.n[0]
    if args.box is not None:
        given["box"] = _box(args.box)
    for key in ("radius", "rmin", "rmax", "seed", "init", "vacancies", "width", "depth", "trials"):
        v = getattr(args, key)
        if v is not None:
            given[key] = v
    if "radii" in params and not ("radius" in params or "rmin" in params):
        # generate.random_packing style: one radii argument (a RadiusDistribution or a number)
        from .generate import RadiusDistribution

        if args.rmin is not None or args.rmax is not None:
            if args.rmin is None or args.rmax is None or args.radius is not None:
                raise ParameterError("pack: give --radius, or both --rmin and --rmax")
            given["radii"] = RadiusDistribution.uniform(args.rmin, args.rmax)
        elif args.radius is not None:
            given["radii"] = RadiusDistribution.mono(args.radius)
        for key in ("radius", "rmin", "rmax"):
            given.pop(key, None)
    accepts_kw = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    # options of one family of kinds: a generator taking **kwargs would pass them on and fail with a TypeError
    family = {"width": "deposited", "depth": "deposited", "trials": "deposited", "init": "random", "vacancies": "random"}
    kwargs = {k: v for k, v in given.items()
              if (accepts_kw or k in params) and args.kind.startswith(family.get(k, ""))}
    # the per-axis forms are alternatives to n: keep only what the signature names
    if "nx" in kwargs and "n" in kwargs and not accepts_kw:
        kwargs.pop("n", None)
    if "shape" in kwargs and ("n" in kwargs or "nx" in kwargs):
        kwargs.pop("shape")
    used = {"n", "nx", "ny", "nz", "shape"}
    ignored = [f"--{k}" for k in ("box", "radius", "rmin", "rmax", "seed", "init", "vacancies", "width", "depth", "trials")
               if k in given and k not in kwargs]
    if "radii" in given and "radii" not in kwargs:
        ignored.append("--radius/--rmin/--rmax")
    if args.n is not None and not (used & set(kwargs)):
        ignored.append("--n")
    if ignored:
        raise ParameterError(f"pack {args.kind}: option(s) {', '.join(ignored)} do not apply to this kind")
    if progress is not None and ("progress" in params or accepts_kw):
        kwargs["progress"] = progress
    try:
        return fn(**kwargs)
    except TypeError as exc:
        raise ParameterError(f"pack {args.kind}: {exc}") from None


def cmd_pack(args) -> int:
    from .io import write_packing

    fn = _generator(args.kind)
    bar = _progress(6, args.quiet)  # the jamming's stages (a bar on a terminal only)
    try:
        packing = _call_generator(fn, args, progress=None if bar is None else _step_progress(bar))
    finally:
        if bar is not None:
            bar.close()
    write_packing(args.out, packing, format=args.format)
    if not args.quiet:
        print(f"wrote {packing.n} particles ({packing.dim}D) to {args.out}")
    return 0


def _crystallinity(packing, contacts):
    """Mean |psi6| with the contacts as bonds (2D), or None (3D, or no contacts)."""
    from .structure import crystallinity

    if packing.dim != 2 or contacts.n == 0:
        return None
    return crystallinity(packing, contacts)


def packing_info(packing, tol: float) -> dict:
    """Statistics of a packing (what ``grainpolar info`` prints)."""
    import numpy as np

    from .contacts import detect_contacts

    c = detect_contacts(packing, tol)
    counts = c.counts(packing.n)
    rattlers = int(np.count_nonzero(counts == 0))
    r = packing.radii
    kept = packing.n - rattlers
    return {
        "n_particles": int(packing.n),
        "n_contacts": int(c.n),
        "dim": int(packing.dim),
        "box": [float(v) for v in packing.extent],
        "coordination": float(2.0 * c.n / packing.n) if packing.n else 0.0,
        "coordination_without_rattlers": float(2.0 * c.n / kept) if kept else 0.0,
        "crystallinity": _crystallinity(packing, c),
        "rattlers": rattlers,
        "solid_fraction": float(packing.solid_fraction),
        "radius": {"min": float(r.min()), "max": float(r.max()), "mean": float(r.mean()), "std": float(r.std())},
        "contact_tolerance": float(tol),
    }


def cmd_info(args) -> int:
    packing = _read(args.packing, args.format, _box(args.box))
    info = packing_info(packing, args.tol)
    if args.json:
        print(json.dumps(info))
        return 0
    r = info["radius"]
    lines = [
        ("particles", f"{info['n_particles']} ({'disks' if info['dim'] == 2 else 'spheres'}, {info['dim']}D)"),
        ("contacts", f"{info['n_contacts']} (tolerance {info['contact_tolerance']:g})"),
        ("box", " ".join(f"{v:.6g}" for v in info["box"])),
        ("coordination 2C/N", f"{info['coordination']:.4f} ({info['coordination_without_rattlers']:.4f} without rattlers)"),
        ("rattlers", str(info["rattlers"])),
        ("crystallinity |psi6|", "-" if info["crystallinity"] is None else f"{info['crystallinity']:.4f}"),
        ("solid fraction", f"{info['solid_fraction']:.4f}"),
        ("radius", f"min {r['min']:.6g}  max {r['max']:.6g}  mean {r['mean']:.6g}  std {r['std']:.3g}"),
    ]
    w = max(len(k) for k, _ in lines)
    for k, v in lines:
        print(f"{k.ljust(w)}  {v}")
    return 0


def _example_options(args, function, keys) -> dict:
    """The given options among ``keys`` for an example's ``function``; one it does not take is a ParameterError."""
    options = {}
    for key in keys:
        value = getattr(args, key, None)
        if value:
            if key not in inspect.signature(function).parameters:
                msg = f"example {args.name!r} has no --{key} option"
                raise ParameterError(msg)
            options[key] = value
    return options


def cmd_example(args) -> int:
    from .examples import case_text, example_module

    module = example_module(args.name)
    if args.print_case:  # the options that change the case file: printed as run would write it
        print(case_text(args.name, **_example_options(args, module.case_text, ("quick", "geometry", "stabilize"))), end="")
        return 0
    out = args.out if args.out is not None else args.name
    bar = _progress(len(getattr(module, "STEPS", ())) or 6, args.quiet)

    progress = _step_progress(bar)
    # options of the nonlinear examples
    extra = _example_options(args, module.run, ("quick", "biaxial", "geometry", "stabilize"))
    try:
        summary = module.run(out, force=args.force, progress=progress, **extra)
    finally:
        if bar is not None:
            bar.close()
    if not args.quiet and "lines" in summary:
        print("\n".join(summary["lines"]))
    elif not args.quiet:
        rows = [[r["method"], _fmt(r["settlement [in]"], ".4f"), _fmt(r["paper [in]"], ".3f"), str(r["DOFs"]),
                 _fmt(r["seconds"], ".3f")] for r in summary["table"]]
        print(_table(rows, ["method", "settlement [in]", "paper [in]", "dofs", "seconds"]))
        for r in summary.get("ratios", []):
            paper = r.get("paper")
            known = paper is not None and paper == paper  # not NaN
            where = f", supports on the {r['supports']}" if r.get("supports") else ""
            print(f"{r['ratio']}{where}: {r['grainpolar']:.3f}" + (f" (paper {paper:.3f})" if known else ""))
        for f in summary.get("findings", []):
            held, total = f["count"]
            print(f"[{'holds' if f['holds'] else 'does not hold'}; {held} of {total} packings] {f['statement']}")
        print(f"{len(summary['files'])} files written to {out} in {summary['seconds']['total']:.1f} s")
    return 0


def cmd_stress(args) -> int:
    from .output import check_output_dir
    from .snapshot import (
        check_same_timestep,
        read_snapshot,
        snapshot_stresses,
        stress_summary,
        unbalanced,
        write_stress_results,
    )

    protect = {"PACKING": args.packing, "--forces": args.forces}
    check_output_dir(args.out, args.force, protect=protect)
    packing = _read(args.packing, args.packing_format, _box(args.box), args.periodic)
    snap = read_snapshot(packing, args.forces, args.format, packing_source=args.packing, columns=args.columns,
                         keywords=args.keywords, history=args.history)
    check_same_timestep(args.packing, snap, args.packing_format)
    stresses = snapshot_stresses(snap, args.arm, args.volume)
    net = unbalanced(snap)
    content = {"packing": str(args.packing)} | stress_summary(snap, stresses, args.arm, args.volume, net)
    out = write_stress_results(args.out, snap, stresses, net, content, force=args.force, protect=protect)
    if args.json:
        print(json.dumps(content))
    elif not getattr(args, "quiet", False):
        ub = content["unbalanced"]
        print(f"{snap.packing.n} particles, {snap.contacts.n} contacts ({snap.format}; "
              f"{content['boundary_contacts']} with walls, {snap.left_out} left out); "
              f"virial pressure {content['virial']['pressure']:.6g}; largest out-of-balance force {ub['max_force']:.6g} "
              f"(particle id {ub['max_force_id']}); wrote {out}")
    return 0


def cmd_cg(args) -> int:
    from .coarse.grid import parse_axes
    from .coarse.output import write_cg_results
    from .coarse.run import cg_summary, coarse_grain, movements_between, read_movement_columns
    from .output import check_output_dir

    protect = {"SNAPSHOT": args.snapshot}
    if args.forces:
        protect["--forces"] = args.forces
    if args.reference:
        protect["--reference"] = args.reference
    check_output_dir(args.out, args.force, protect=protect)
    if args.reference and args.movements:
        raise ParameterError("--reference and --movements: expected one source of movements, got both")
    # the cell before the contacts: branch vectors across its sides by minimum image
    packing = _read(args.snapshot, args.packing_format, _box(args.box), args.periodic)
    contacts = forces = None
    source = None
    if args.forces:
        from .snapshot import check_same_timestep, read_snapshot

        snap = read_snapshot(packing, args.forces, args.format, packing_source=args.snapshot, columns=args.columns,
                             keywords=args.keywords, history=args.history)
        check_same_timestep(args.snapshot, snap, args.packing_format)
        contacts, forces, source = snap.contacts, snap.forces, snap.source
    movements = reference = None
    if args.reference:
        reference = _read(args.reference, args.packing_format, _box(args.box), args.periodic)
        movements = movements_between(reference, packing)
    elif args.movements:
        movements = read_movement_columns(args.snapshot, packing)
    average = parse_axes(args.average, packing.dim) if args.average else ()
    grid, fields = coarse_grain(packing, args.width, args.grid, kernel=args.kernel, contacts=contacts, forces=forces,
                                movements=movements, reference=reference, box=_box(args.box), average=average,
                                nq=args.nq, clip=args.clip)
    summary = {"snapshot": str(args.snapshot), "forces": source,
               "movements": ("positions of --reference (rotations zero: positions files carry none)" if args.reference
                             else "ux.. and rot.. columns of SNAPSHOT" if args.movements else None)}
    summary |= cg_summary(grid, args.kernel, args.width, fields, packing)
    out = write_cg_results(args.out, grid, fields, summary, force=args.force, protect=protect,
                           figures=not args.no_figures)
    if args.json:
        print(json.dumps(summary))
    elif not getattr(args, "quiet", False):
        valid = f", {summary['fit_valid_nodes']} nodes with movement fits" if "fit_valid_nodes" in summary else ""
        print(f"{packing.n} particles{', ' + str(contacts.n) + ' contacts' if contacts is not None else ''} onto "
              f"{' x '.join(str(n) for n in grid.shape)} nodes ({args.kernel}, w = {args.width:g}){valid}; wrote {out}")
    return 0


# ================================================================= parser
_PERIODIC_HELP = ("periodic cell: 'file' (default: the axes the file declares, LAMMPS BOX BOUNDS pp; none for formats "
                  "that declare none), 'none' (the box's sides are walls) or the axes, e.g. xy, xyz; contacts across "
                  "the cell by minimum image")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (subcommands run, tensor, pack, info)."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks of errors")
    common.add_argument("--quiet", "-q", action="store_true", default=argparse.SUPPRESS, help="print nothing but errors and warnings")

    p = argparse.ArgumentParser(prog=PROG, description="Micropolar continuum of granular packings: static DEM and MFEM.")
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    p.add_argument("--debug", action="store_true", default=False, help="show tracebacks of errors")
    p.add_argument("--quiet", "-q", action="store_true", default=False, help="print nothing but errors and warnings")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    r = sub.add_parser("run", parents=[common], help="solve a case file and write its results")
    r.add_argument("case", metavar="CASE.toml", help="the case file: packing, springs, supports, loads, methods "
                   "(see docs/user-guide.md)")
    r.add_argument("--out", metavar="DIR", help="output folder (default: the case's [output] dir)")
    r.add_argument("--force", action="store_true", help="replace an existing non-empty output folder")
    r.add_argument("--methods", metavar="M1,M2", help="comma-separated methods, overriding [solve] methods")
    r.add_argument("--no-report", action="store_true",
                   help="write only summary.json and the result tables (default: also the report, figures and "
                        "ParaView files)")
    r.set_defaults(func=cmd_run)

    rp = sub.add_parser("report", parents=[common], help="redraw the report of a finished output folder (no solving)")
    rp.add_argument("outdir", metavar="OUTDIR", help="a folder written by 'grainpolar run' (without --no-report)")
    rp.add_argument("--paraview", action="store_true", help="also rewrite the ParaView files (default: keep them)")
    rp.set_defaults(func=cmd_report)

    t = sub.add_parser("tensor", parents=[common], help="print the assembly-average constitutive tensor A")
    t.add_argument("packing", metavar="PACKING", help="packing file: CSV (id, x, y, [z,] r), LAMMPS dump, YADE, "
                   "MercuryDPM (format from the suffix, or --format)")
    t.add_argument("--kn", type=float, required=True, help="normal contact spring k_n [force/length], > 0")
    t.add_argument("--ks", type=float, required=True, help="tangential contact spring k_s [force/length], >= 0")
    t.add_argument("--gt", type=float, default=0.0,
                   help="rotational spring g_t about the contact's t axis (x3 in 2D) [force*length/rad] (default 0, "
                        "as [springs] gt)")
    t.add_argument("--kt", type=float, help="3D: second tangential spring k_t [force/length] (default: --ks)")
    t.add_argument("--gn", type=float, help="3D: twisting spring g_n [force*length/rad] (default: --gt)")
    t.add_argument("--gs", type=float, help="3D: rolling spring g_s [force*length/rad] (default: --gt)")
    t.add_argument("--tol", type=float, default=0.01, help="relative contact gap tolerance (default 0.01)")
    t.add_argument("--box", type=float, nargs="+", metavar="X",
                   help="box x0 y0 [z0] x1 y1 [z1] [length] (default: the file's box, else the particles' bounding box)")
    t.add_argument("--format", help="packing file format (default: from the suffix)")
    t.add_argument("--json", action="store_true", help="print JSON {dim, components, A}")
    t.add_argument("--periodic", metavar="AXES", default="file", help=_PERIODIC_HELP)
    t.add_argument("--relaxed", action="store_true",
                   help="also the relaxed tensor A_relaxed of a periodic cell (DEM fluctuations; needs --periodic "
                        "along every axis) and A_relaxed / A; JSON adds A_relaxed, ratio, moduli")
    t.set_defaults(func=cmd_tensor)

    k = sub.add_parser("pack", parents=[common], help="write a generated packing")
    k.add_argument("kind", choices=list(_PACK_KINDS), help="what to generate: a lattice, a jammed random packing "
                   "or a gravity deposit")
    k.add_argument("--out", required=True, metavar="FILE", help="packing file to write (format from its suffix)")
    k.add_argument("--n", type=int, nargs="+", metavar="N", help="particle count (random, deposited) or counts per axis (lattices); required")
    k.add_argument("--box", type=float, nargs="+", metavar="X", help="box x0 y0 [z0] x1 y1 [z1] [length] to fill")
    k.add_argument("--radius", type=float, help="particle radius [length units of --box] (lattices: default 0.5; "
                                               "random kinds: equal radii, scaled to jam in --box)")
    k.add_argument("--rmin", type=float, help="random kinds: radii uniform in [rmin, rmax]; only their ratio matters, "
                                             "the jammed size fills --box (default 0.4 and 0.6)")
    k.add_argument("--rmax", type=float, help="see --rmin")
    k.add_argument("--seed", type=int, help="random kinds: seed (default 0); the same seed gives the same file")
    k.add_argument("--init", choices=["random", "hex"],
                   help="random-disks/-spheres start positions: random (default, a disordered packing) or hex "
                        "(disks only: a hexagonal lattice fitted to the box, near-crystalline once jammed)")
    k.add_argument("--vacancies", type=float, metavar="F",
                   help="with --init hex: smallest fraction of the lattice sites left empty, in [0, 0.5) "
                        "(default 0.03); e.g. --init hex --vacancies 0.03 --rmin 0.995 --rmax 1.005")
    k.add_argument("--width", type=float, metavar="W",
                   help="deposited-disks/-spheres: width of the box (walls at x = 0 and W, floor at y = 0)")
    k.add_argument("--depth", type=float, metavar="D",
                   help="deposited-spheres: box size along z (walls at z = 0 and D; default: --width)")
    k.add_argument("--trials", type=int, metavar="K",
                   help="deposited-disks/-spheres: drop points tried per particle, the lowest rest kept "
                        "(default 1; more: denser)")
    k.add_argument("--format", help="file format (default: from the suffix)")
    k.set_defaults(func=cmd_pack)

    i = sub.add_parser("info", parents=[common], help="packing statistics")
    i.add_argument("packing", metavar="PACKING", help="packing file (format from the suffix, or --format)")
    i.add_argument("--tol", type=float, default=0.01, help="relative contact gap tolerance (default 0.01)")
    i.add_argument("--box", type=float, nargs="+", metavar="X",
                   help="box x0 y0 [z0] x1 y1 [z1] [length] (default: the file's box, else the particles' bounding box)")
    i.add_argument("--format", help="packing file format (default: from the suffix)")
    i.add_argument("--json", action="store_true", help="print the statistics as JSON")
    i.set_defaults(func=cmd_info)

    st = sub.add_parser("stress", parents=[common],
                        help="particle stresses, their average, the virial and out-of-balance of a DEM snapshot")
    st.add_argument("packing", metavar="PACKING", help="positions and radii (ids matched to the force file's)")
    st.add_argument("--forces", required=True, metavar="FILE", help="contact forces: a LAMMPS/LIGGGHTS dump local, a "
                    "MercuryDPM .fstat, the YADE CSV or a grainpolar contacts CSV")
    st.add_argument("--format", help="format of --forces: lammps-local, liggghts-local, mercury-fstat, yade-csv, "
                    "grainpolar-contacts (default: from the file)")
    st.add_argument("--columns", metavar="ROLES", help="lammps-local: the role of each ENTRIES column, e.g. "
                    "'- id1 id2 fx fy fz p1 p2 p3 p5 p6 p7' ('-' ignores a column)")
    st.add_argument("--keywords", metavar="KW", help="liggghts-local: the keywords given to compute pair/gran/local "
                    "(default: pos vel id force torque history contactArea)")
    st.add_argument("--history", type=int, metavar="N", help="liggghts-local: number of history values (to find "
                    "contactPoint after them)")
    st.add_argument("--arm", choices=["half-branch", "contact"], default="half-branch",
                    help="lever arm: half the branch vector (the paper, default) or centre to contact point (YADE)")
    st.add_argument("--volume", choices=["cell", "solid"], default="cell",
                    help="divide by V^a = v^a / n (the paper, default) or 4/3 pi R^3 (YADE, also for disks)")
    st.add_argument("--periodic", metavar="AXES", default="file",
                    help=_PERIODIC_HELP + "; contacts through a side (LIGGGHTS id flag 1) kept")
    st.add_argument("--packing-format", help="format of PACKING (default: from its suffix)")
    st.add_argument("--box", type=float, nargs="+", metavar="X", help="box x0 y0 [z0] x1 y1 [z1] of PACKING")
    st.add_argument("--out", required=True, metavar="DIR", help="output folder: particle_stresses.csv, summary.json")
    st.add_argument("--force", action="store_true", help="replace an existing non-empty output folder")
    st.add_argument("--json", action="store_true", help="print summary.json")
    st.set_defaults(func=cmd_stress)

    cg = sub.add_parser("cg", parents=[common], help="coarse-grained fields of a snapshot: density, stress, couple "
                        "stress, displacement, rotation, strain, curvature (fields.vti, figures)")
    cg.add_argument("snapshot", metavar="SNAPSHOT", help="positions and radii (a packing file; with --forces the "
                    "snapshot's contacts)")
    cg.add_argument("--forces", metavar="FILE", help="contact forces, as for 'grainpolar stress' (a LAMMPS/LIGGGHTS "
                    "dump local, a .fstat, the YADE CSV or a grainpolar contacts CSV): stress fields")
    cg.add_argument("--format", help="format of --forces (default: from the file)")
    cg.add_argument("--columns", metavar="ROLES", help="lammps-local: the role of each ENTRIES column")
    cg.add_argument("--keywords", metavar="KW", help="liggghts-local: the keywords of compute pair/gran/local")
    cg.add_argument("--history", type=int, metavar="N", help="liggghts-local: number of history values")
    cg.add_argument("--reference", metavar="SNAPSHOT0", help="positions at the reference instant (same ids): "
                    "displacement u = x - x0, its fields, strain and curvature")
    cg.add_argument("--movements", action="store_true", help="take the movements from SNAPSHOT's ux, uy[, uz], "
                    "rot | rx, ry, rz columns (a grainpolar <method>_particles.csv)")
    cg.add_argument("--width", type=float, required=True, metavar="W", help="kernel width [length]: the Gaussian's "
                    "standard deviation (cutoff 3W) or Lucy's cutoff")
    cg.add_argument("--grid", type=int, nargs="+", required=True, metavar="N", help="cells along each resolved axis")
    cg.add_argument("--kernel", choices=["lucy", "gaussian"], default="lucy", help="coarse-graining kernel (default lucy)")
    cg.add_argument("--average", metavar="AXES", help="axes averaged over, e.g. x (then --grid NY): a profile")
    cg.add_argument("--nq", type=int, default=4, help="Gauss points along each branch vector (default 4)")
    cg.add_argument("--clip", action="store_true", help="Gauss points on the part of each branch vector inside the "
                    "kernel's support: more accurate node values, the stress integral no longer exact")
    cg.add_argument("--periodic", metavar="AXES", default="file",
                    help=_PERIODIC_HELP + "; the kernel mass beyond a side counted on the opposite one (the grid "
                         "must span the cell); movements from --reference to the nearest image")
    cg.add_argument("--packing-format", help="format of SNAPSHOT and --reference (default: from the suffix)")
    cg.add_argument("--box", type=float, nargs="+", metavar="X", help="box x0 y0 [z0] x1 y1 [z1]: the packing's "
                    "and the grid's (default: the particles' bounding box)")
    cg.add_argument("--out", required=True, metavar="DIR", help="output folder: fields.vti, summary.json, figures/")
    cg.add_argument("--force", action="store_true", help="replace an existing non-empty output folder")
    cg.add_argument("--no-figures", action="store_true", help="write no figures")
    cg.add_argument("--json", action="store_true", help="print summary.json")
    cg.set_defaults(func=cmd_cg)

    from .examples import EXAMPLES

    e = sub.add_parser("example", parents=[common], help="run a shipped example end to end (the paper's: chang-ma)")
    e.add_argument("name", choices=list(EXAMPLES), help="the example: " + ", ".join(EXAMPLES))
    e.add_argument("--out", metavar="DIR", help="output folder (default: the example's name)")
    e.add_argument("--force", action="store_true", help="replace an existing non-empty output folder")
    e.add_argument("--print-case", action="store_true", help="print the example's case file and exit")
    e.add_argument("--quick", action="store_true", help="biaxial, strip-footing: the small version (for tests)")
    e.add_argument("--biaxial", metavar="DIR", help="strip-footing: read the friction angles from this biaxial output")
    e.add_argument("--geometry", choices=["small", "updated"],
                   help="biaxial, strip-footing: the DEM's contacts on the packing as given (small, the default) or "
                        "rebuilt at the moved packing after each step (updated: large displacements)")
    e.add_argument("--stabilize", type=float, metavar="S",
                   help="biaxial, strip-footing: a dashpot of S x its springs on each contact ([solve] stabilize), so "
                        "that a particle that loses its equilibrium moves slowly instead of stopping the run "
                        "(default 0: static steps)")
    e.set_defaults(func=cmd_example)
    return p


#: Signals handled like Ctrl-C: the run stops, no temporary folder remains, the old results stay.
_STOP_SIGNALS = tuple(getattr(signal, s) for s in ("SIGTERM", "SIGHUP") if hasattr(signal, s))


def _raise_interrupted(signum, frame):
    for s in _STOP_SIGNALS:  # a second signal must not cut the clean-up short
        signal.signal(s, signal.SIG_IGN)
    raise Interrupted(signum)


@contextmanager
def _signals_interrupt():
    """While the block runs, SIGTERM and SIGHUP raise :class:`~grainpolar.errors.Interrupted`."""
    previous = {}
    try:
        for s in _STOP_SIGNALS:
            previous[s] = signal.signal(s, _raise_interrupted)
    except ValueError:  # not the main thread: leave the handlers alone
        pass
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def _memory_message(command: str, exc: MemoryError) -> str:
    detail = " ".join(str(exc).split())
    return (f"{command}: out of memory{': ' + detail if detail else ''}; the request is too large for this "
            f"machine (use a smaller packing or mesh, or a smaller contact tolerance)")


def _version() -> str:
    from . import __version__

    return __version__


def main(argv=None) -> int:
    """Run the command line; returns the exit code (0 ok, 1 internal error, 2 user error, 130 Ctrl-C, 128 + signal)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return int(exc.code) if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    debug = bool(getattr(args, "debug", False))
    with warnings.catch_warnings(), _signals_interrupt():
        warnings.filterwarnings("default" if _root_rank() else "ignore", category=UserWarning)
        warnings.showwarning = _show_warning
        try:
            _only_run_under_mpi(args.command)
            return int(args.func(args) or 0)
        except KeyboardInterrupt as exc:
            if debug:
                raise
            if isinstance(exc, Interrupted):
                _err(f"{PROG}: {exc}")
                return 128 + exc.signum
            _err(f"{PROG}: interrupted")
            return 130
        except GrainpolarError as exc:
            if debug:
                raise
            if _root_rank():  # under mpiexec every rank raises it: rank 0 says it
                _err(f"{PROG}: error: {' '.join(str(exc).split())}")
            return 2
        except MemoryError as exc:  # a request too large for the machine, never an internal error
            if debug:
                raise
            _err(f"{PROG}: error: {_memory_message(args.command, exc)}")
            return 2
        except BrokenPipeError:  # e.g. piped into head
            return 1
        except Exception as exc:  # noqa: BLE001 - the CLI's last line of defence
            if debug:
                raise
            _err(f"{PROG}: internal error: {type(exc).__name__}: {' '.join(str(exc).split())} (rerun with --debug for the traceback)")
            _abort_mpi_job()
            return 1


def _only_run_under_mpi(command: str) -> None:
    """Under mpiexec only ``run`` shares its work; any other command would run P times into the same files."""
    from .parallel.mpi import launched_size

    if command != "run" and launched_size() > 1:
        msg = (f"'{PROG} {command}' does not run under mpiexec ({launched_size()} ranks would each do all of it): "
               f"only '{PROG} run' shares its work among the ranks")
        raise ParameterError(msg)


def _root_rank() -> bool:
    from .parallel.mpi import launched_rank

    return launched_rank() == 0


def _abort_mpi_job() -> None:
    """Under mpiexec, end every rank: the others may be waiting for this one in a collective call."""
    from .parallel.mpi import launched_size

    if launched_size() > 1 and "mpi4py" in sys.modules:
        from mpi4py import MPI

        MPI.COMM_WORLD.Abort(1)


def console() -> None:
    """The ``grainpolar`` command: :func:`main`, then an exit without the interpreter's teardown.

    After a run the interpreter's finalization (every module's objects destroyed one by one: numba's
    loaded kernels, the arrays) took 0.25-0.3 s of a 2.9 s run at 2D 1e5 disks.  The exit handlers
    still run (logging, multiprocessing, temporary folders, MPI) and the streams are flushed; every
    output file is closed by then.  ``python -m grainpolar.cli`` and :func:`main` keep the normal exit.
    """
    import atexit
    import os

    code = main()
    try:
        atexit._run_exitfuncs()  # what a normal exit runs first (stable since Python 3.0)
        sys.stdout.flush()
        sys.stderr.flush()
    except BrokenPipeError:  # piped into head: nothing left to say
        code = code or 1
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
