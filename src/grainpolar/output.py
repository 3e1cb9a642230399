"""Atomic output folders: everything is written to a temporary sibling, then renamed into place."""

from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

from .errors import OutputError

__all__ = ["check_output_dir", "staged_folder"]


def _is_nonempty_dir(p: Path) -> bool:
    try:
        return any(p.iterdir())
    except (FileNotFoundError, NotADirectoryError):
        return False


def check_output_dir(out_dir, force: bool = False) -> Path:
    """Fail early when ``out_dir`` cannot take new results.

    Returns
    -------
    Path
        The absolute folder.

    Raises
    ------
    OutputError
        It is a file, or a non-empty folder and ``force`` is False.
    """
    out = Path(out_dir).absolute()
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    if _is_nonempty_dir(out) and not force:
        raise OutputError(f"{out}: output folder exists and is not empty; use --force (force=True) to replace it")
    return out


@contextmanager
def staged_folder(out_dir, force: bool = False):
    """Write a folder atomically.

    Yields a temporary sibling folder; when the block ends without an error
    (or Ctrl-C) it replaces ``out_dir`` (the old one is renamed aside, the new
    one renamed in, then the old one deleted).  On any failure the temporary
    folder is removed and ``out_dir`` is left as it was: the old results or
    the new, never a mix.

    Raises
    ------
    OutputError
        ``out_dir`` exists and is not empty (without ``force``), is a file, or
        cannot be written.
    """
    out = check_output_dir(out_dir, force)
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=parent))
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the output folder ({exc.strerror or exc})") from None
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it owner-only; results are ordinary files
    old = None
    try:
        try:
            yield tmp
        except OSError as exc:
            raise OutputError(f"{out}: cannot write the results ({exc.strerror or exc})") from None
        if out.exists():
            if _is_nonempty_dir(out):
                if not force:  # appeared while we were writing
                    raise OutputError(f"{out}: output folder exists and is not empty; use --force to replace it")
                old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=parent))
                os.replace(out, old / "previous")
            else:
                out.rmdir()
        try:
            os.replace(tmp, out)
        except BaseException:
            if old is not None:  # put the old results back
                os.replace(old / "previous", out)
            raise
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and not (old / "previous").exists():
            shutil.rmtree(old, ignore_errors=True)
        raise OutputError(f"{out}: cannot move the results into place ({exc.strerror or exc})") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and not (old / "previous").exists():
            shutil.rmtree(old, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
