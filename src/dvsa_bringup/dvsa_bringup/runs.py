"""Run folders: ``<runs>/<UTC time>_<name>``, one naming for ``dvsa`` and the recorder.

A run folder is created fresh and never reused: when one of the same second and name exists,
``-2``, ``-3``, ... is appended (generated names never fail). Names are plain file names (letters,
digits, ``_.-``, no leading dot), so a run cannot leave the runs folder.
"""
from __future__ import annotations

import datetime as _dt
import os
import re
from pathlib import Path

from .errors import OutputExistsError, RunFolderError, UnsafeNameError

STAMP_FORMAT = "%Y%m%dT%H%M%SZ"
SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
MAX_CLASHES = 1000


def check_name(value: str, what: str) -> str:
    """Return ``value`` if it is a plain file name (letters, digits, ``_.-``, no leading dot).

    Raises
    ------
    UnsafeNameError : ``value`` is empty, holds ``/`` or other characters, or starts with a dot.
    """
    if not SAFE_NAME.match(value):
        raise UnsafeNameError(f"{what} {value!r} must be a plain name of letters, digits and '_.-' "
                              "(no '/', no leading '.'), so the run stays inside the runs folder")
    return value


def new_run_dir(root: str | os.PathLike[str], name: str, now: _dt.datetime | None = None) -> Path:
    """Create and return ``root/<UTC time>_<name>`` (``-2``, ``-3``, ... appended on a clash).

    Parameters
    ----------
    root : the runs folder (created with its parents if missing).
    name : the run's name after the time stamp (a plain name, see :func:`check_name`).
    now : the time in the name (UTC; ``datetime.now(timezone.utc)`` if None).

    Raises
    ------
    UnsafeNameError : ``name`` is not a plain name.
    RunFolderError : the runs folder cannot be created or written, or no free name is left.
    """
    check_name(name, "run name")
    base = Path(root).expanduser().resolve()
    try:
        base.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunFolderError(f"cannot create output folder {base}: {exc.strerror}") from None
    if not os.access(base, os.W_OK):
        raise RunFolderError(f"output folder {base} is not writable")
    stamp = (now or _dt.datetime.now(_dt.timezone.utc)).strftime(STAMP_FORMAT)
    for n in range(1, MAX_CLASHES + 1):
        path = base / (f"{stamp}_{name}" + (f"-{n}" if n > 1 else ""))
        try:
            path.mkdir()  # atomic: two runs started in the same second get different folders
        except FileExistsError:
            continue
        return path
    raise RunFolderError(f"no free run folder for {stamp}_{name} under {base} after {MAX_CLASHES} tries")


def resolve_output(output: str, runs_dir: str, suffix: str, now: _dt.datetime | None = None) -> Path:
    """The recorder's bag folder: ``output`` if given (must not exist), else ``<new run folder>/bag``.

    Parameters
    ----------
    output : explicit bag folder; empty for the default.
    runs_dir : folder holding the run folders (default layout ``runs/<UTC time>_<suffix>/bag``).
    suffix : the run folder's name after the time stamp.
    now : the time used in the default name (UTC; now if None).

    Raises
    ------
    OutputExistsError : ``output`` exists already (a bag is never overwritten).
    UnsafeNameError, RunFolderError : see :func:`new_run_dir`.
    """
    if output:
        path = Path(output).expanduser()
        if path.exists():
            raise OutputExistsError(f"output {str(path)!r} exists already: a bag is never overwritten; "
                                    "give a new folder (it is created, with its parents)")
        return path
    return new_run_dir(runs_dir, suffix, now) / "bag"
