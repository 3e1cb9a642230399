"""Atomic, safe output folders: written to a temporary sibling, then renamed into place.

Every folder grainpolar writes (``grainpolar run``, the examples,
:func:`grainpolar.results.write_results`) goes through :func:`staged_folder`,
which guarantees:

* **the old results or the new, never a mix**: the results are written into a
  short-named temporary sibling (``.gp-tmp-XXXXXXXX``) that is renamed into
  place; on any failure, Ctrl-C or a signal the CLI handles (SIGTERM, SIGHUP)
  it is removed and the folder is left as it was;
* **only grainpolar's own folders are replaced**: each folder it writes holds a
  manifest, :data:`MARKER`, listing its files; ``force`` replaces a non-empty
  folder only when it has the manifest and holds no file the manifest does not
  list;
* **inputs are never deleted**: an output folder that is, or contains, the
  folder of an input (``protect``) is refused, with or without ``force``.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

from .errors import OutputError

__all__ = ["MARKER", "check_output_dir", "staged_folder", "read_manifest", "record_files"]

#: Name of the manifest grainpolar writes into every output folder.
MARKER = ".grainpolar-output"

_TMP_PREFIX = ".gp-tmp-"  # short: a 250-character output name still fits NAME_MAX beside it
_OLD_PREFIX = ".gp-old-"
_DEFERRED = tuple(getattr(signal, s) for s in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, s))
_SHOWN_FILES = 3


@contextmanager
def _signals_deferred():
    """Hold back SIGINT, SIGTERM and SIGHUP while the block runs; raise them again after it.

    Python-level handlers, not a signal mask: a process-directed signal reaches
    any thread that does not block it (numpy's BLAS threads), so masking the
    main thread alone would not defer it.  Outside the main thread (where
    handlers cannot be set, and do not run) nothing is changed.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending = []
    previous = {}
    for s in _DEFERRED:
        if signal.getsignal(s) is not None:  # None: a handler not set from Python, left alone
            previous[s] = signal.signal(s, lambda signum, frame: pending.append(signum))
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        for s in dict.fromkeys(pending):  # now the previous handler acts (SIG_DFL: the process ends)
            signal.raise_signal(s)


def _is_nonempty_dir(p: Path) -> bool:
    try:
        return any(p.iterdir())
    except (FileNotFoundError, NotADirectoryError):
        return False


def _files_under(root: Path) -> list[str]:
    """Relative POSIX paths of every non-folder entry under ``root`` (links not followed)."""
    found = []
    for top, dirs, files in os.walk(root):
        rel = Path(top).relative_to(root)
        found.extend((rel / f).as_posix() for f in files)
        found.extend((rel / d).as_posix() for d in dirs if os.path.islink(os.path.join(top, d)))
    return sorted(found)


def read_manifest(folder) -> dict | None:
    """The manifest of an output folder grainpolar wrote, or None when it has none.

    Parameters
    ----------
    folder : path-like

    Returns
    -------
    dict or None
        ``{"written_by": "grainpolar", "version": str, "files": [str, ...]}``
        (files relative to ``folder``, POSIX separators); None when the
        manifest is missing or is not grainpolar's.
    """
    try:
        data = json.loads((Path(folder) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("written_by") != "grainpolar" or not isinstance(data.get("files"), list):
        return None
    return data


def _manifest_text(files) -> str:
    from . import __version__

    return json.dumps({"written_by": "grainpolar", "version": __version__, "files": sorted(set(files))}, indent=1) + "\n"


def _write_manifest(folder: Path, files) -> None:
    """Write ``folder``'s manifest atomically (a temporary file renamed over it)."""
    fd, tmp = tempfile.mkstemp(prefix=".gp-manifest-", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(_manifest_text(files))
        os.replace(tmp, folder / MARKER)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _manifest_owner(folder: Path) -> tuple[Path, dict] | None:
    """The nearest folder at or above ``folder`` holding a grainpolar manifest, and the manifest."""
    for f in (folder, *folder.parents):
        manifest = read_manifest(f)
        if manifest is not None:
            return f, manifest
    return None


def _listed(out: Path) -> set[str] | None:
    """Files under ``out`` (relative) that grainpolar wrote, or None when no manifest speaks for ``out``.

    Its own manifest, else the entries under ``out`` of the nearest manifest above it (a
    subfolder such as ``figures/`` rewritten on its own), plus the entries of any manifest
    in a subfolder.
    """
    own = read_manifest(out)
    if own is not None:
        listed = set(own["files"]) | {MARKER}
    else:
        owner = _manifest_owner(out.parent)
        if owner is None:
            return None
        prefix = out.relative_to(owner[0]).as_posix() + "/"
        listed = {f[len(prefix):] for f in owner[1]["files"] if f.startswith(prefix)}
        if not listed:
            return None
    for top, _, files in os.walk(out):
        if MARKER in files and Path(top) != out:
            nested = read_manifest(top)
            if nested is not None:
                rel = Path(top).relative_to(out)
                listed |= {(rel / f).as_posix() for f in [*nested["files"], MARKER]}
    return listed


def _check_replaceable(out: Path) -> None:
    """Raise unless the non-empty folder ``out`` is one grainpolar wrote and holds nothing else."""
    listed = _listed(out)
    if listed is None:
        msg = (f"{out}: --force (force=True) only replaces a folder that grainpolar wrote, and this one has no "
               f"{MARKER} manifest; remove or rename it yourself, or choose another output folder")
        raise OutputError(msg)
    extra = [f for f in _files_under(out) if f not in listed]
    if extra:
        shown = ", ".join(extra[:_SHOWN_FILES]) + (f" and {len(extra) - _SHOWN_FILES} more" if len(extra) > _SHOWN_FILES else "")
        msg = (f"{out}: --force (force=True) would delete {len(extra)} file(s) that grainpolar did not write "
               f"({shown}); move them out or choose another output folder")
        raise OutputError(msg)


def record_files(paths) -> None:
    """Add files written straight into an output folder to the manifest above them.

    For code that adds files to a finished output folder without
    :func:`staged_folder` (e.g. a redrawn report): without this, ``--force``
    would later refuse to replace the folder, since the manifest does not
    list them.  Paths under no manifest are ignored.

    Parameters
    ----------
    paths : iterable of path-like
        Files (or folders: every file under them).
    """
    by_owner: dict[Path, tuple[dict, set]] = {}
    for p in paths:
        p = Path(p).absolute()
        owner = _manifest_owner(p.parent)
        if owner is None:
            continue
        root, manifest = owner
        entry = by_owner.setdefault(root, (manifest, set()))
        rel = p.relative_to(root).as_posix()
        entry[1].update(f"{rel}/{f}" for f in _files_under(p)) if p.is_dir() else entry[1].add(rel)
    with _signals_deferred():
        for root, (manifest, new) in by_owner.items():
            _write_manifest(root, [*manifest["files"], *new])


def _register_in_owner(out: Path) -> None:
    """List the files of ``out`` (just moved in) in the manifest of a grainpolar folder above it."""
    owner = _manifest_owner(out.parent)
    if owner is None:
        return
    root, manifest = owner
    prefix = out.relative_to(root).as_posix() + "/"
    kept = [f for f in manifest["files"] if not f.startswith(prefix)]
    _write_manifest(root, kept + [prefix + f for f in _files_under(out)])


def _input_items(protect) -> list[tuple[str, Path]]:
    if protect is None:
        return []
    if isinstance(protect, (str, os.PathLike)):
        protect = [protect]
    items = protect.items() if hasattr(protect, "items") else (("input", p) for p in protect)
    return [(str(label), Path(p)) for label, p in items if p is not None]


def _check_inputs(out: Path, protect) -> None:
    """Raise when ``out`` equals or contains the folder of an input."""
    real_out = Path(os.path.realpath(out))
    for label, path in _input_items(protect):
        real = Path(os.path.realpath(Path(path).absolute()))
        folder = real if real.is_dir() else real.parent
        if folder == real_out:
            how = "is the folder of"
        elif real_out in folder.parents:
            how = "contains"
        else:
            continue
        msg = (f"{out}: the output folder {how} the input {label} {Path(path).absolute()}, which writing the "
               f"results would delete; choose an output folder that holds no input (e.g. a new subfolder)")
        raise OutputError(msg)


def _check_parents(out: Path) -> None:
    """Raise when an existing ancestor of ``out`` is not a folder (a file)."""
    for parent in out.parents:
        try:
            if parent.exists() or parent.is_symlink():
                if not parent.is_dir():
                    msg = f"{out}: cannot create the output folder: {parent} is a file, not a folder"
                    raise OutputError(msg)
                return
        except OSError:  # unreadable ancestor: mkdir reports it
            return


def check_output_dir(out_dir, force: bool = False, protect=None) -> Path:
    """Fail early when ``out_dir`` cannot take new results.

    Parameters
    ----------
    out_dir : path-like
        The output folder.
    force : bool
        Allow replacing a non-empty folder that grainpolar wrote (it holds the
        :data:`MARKER` manifest and no file the manifest does not list).
    protect : path-like, iterable of path-like or mapping {label: path-like}, optional
        The inputs (files or folders) that must survive: an output folder
        that is, or contains, the folder of one is refused, even with
        ``force``.  Labels name them in the message (e.g. ``"packing.file"``).

    Returns
    -------
    Path
        The absolute folder.

    Raises
    ------
    OutputError
        It is a file, lies under a file, is a filesystem root, is or contains
        the folder of an input, or is a non-empty folder and ``force`` is
        False or grainpolar did not write it.
    """
    out = Path(out_dir).absolute()
    if out.parent == out:
        msg = f"{out}: is a filesystem root; choose an output folder below it"
        raise OutputError(msg)
    _check_inputs(out, protect)
    if out.exists() and not out.is_dir():
        msg = f"{out}: exists and is not a folder"
        raise OutputError(msg)
    _check_parents(out)
    if _is_nonempty_dir(out):
        if not force:
            msg = f"{out}: output folder exists and is not empty; use --force (force=True) to replace it"
            raise OutputError(msg)
        _check_replaceable(out)
    return out


def _remove(path: Path | None) -> None:
    if path is not None:
        shutil.rmtree(path, ignore_errors=True)


@contextmanager
def staged_folder(out_dir, force: bool = False, protect=None):
    """Write a folder atomically.

    Yields a temporary sibling folder (``.gp-tmp-XXXXXXXX``); when the block
    ends without an error it gets the :data:`MARKER` manifest and replaces
    ``out_dir`` (the old one is renamed aside, the new one renamed in, then
    the old one deleted; signals are held back during the swap).  On any
    failure, Ctrl-C or :class:`~grainpolar.errors.Interrupted` the temporary
    folder is removed and ``out_dir`` is left as it was: the old results or
    the new, never a mix.

    Parameters
    ----------
    out_dir : path-like
    force : bool
        Replace a non-empty folder that grainpolar wrote.
    protect : path-like, iterable or mapping, optional
        Inputs that must survive, as for :func:`check_output_dir`.

    Raises
    ------
    OutputError
        As :func:`check_output_dir`, or the folder cannot be written.
    """
    out = check_output_dir(out_dir, force, protect)
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        msg = f"{out}: cannot create the output folder ({exc.strerror or exc})"
        raise OutputError(msg) from None
    tmp = old = None
    swapped = False
    try:
        with _signals_deferred():  # the temporary folder exists only inside the try below
            tmp = Path(tempfile.mkdtemp(prefix=_TMP_PREFIX, dir=parent))
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it owner-only; results are ordinary files
    except BaseException as exc:  # also a signal held back until the end of the block
        _remove(tmp)
        if isinstance(exc, OSError):
            msg = f"{out}: cannot create the output folder ({exc.strerror or exc})"
            raise OutputError(msg) from None
        raise
    try:
        try:
            yield tmp
            _write_manifest(tmp, [f for f in _files_under(tmp) if f != MARKER])
        except OSError as exc:
            msg = f"{out}: cannot write the results ({exc.strerror or exc})"
            raise OutputError(msg) from None
        with _signals_deferred():
            if out.exists():
                if _is_nonempty_dir(out):  # check again: it may have changed while we were writing
                    if not force:
                        msg = f"{out}: output folder exists and is not empty; use --force to replace it"
                        raise OutputError(msg)
                    _check_replaceable(out)
                    old = Path(tempfile.mkdtemp(prefix=_OLD_PREFIX, dir=parent))
                    os.replace(out, old / "previous")
                else:
                    out.rmdir()
            try:
                os.replace(tmp, out)
            except BaseException:
                if old is not None:  # put the old results back
                    os.replace(old / "previous", out)
                raise
            swapped = True
            _register_in_owner(out)
    except OSError as exc:
        msg = f"{out}: cannot move the results into place ({exc.strerror or exc})"
        raise OutputError(msg) from None
    finally:
        if not swapped:
            _remove(tmp)
        if old is not None and (swapped or not (old / "previous").exists()):
            _remove(old)  # the replaced results, or an empty folder; never results not back in place
