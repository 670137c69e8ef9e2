"""Folders built whole under a hidden name beside their final one, then put in place in one
step, and the leftovers of builders that were killed on the way.

A staging folder of ``out`` is ``.NAME.PID.RANDOM.KIND`` in ``out``'s parent: NAME is
``out``'s name, PID the builder's process, KIND ``partial`` (being built) or ``old`` (a
replaced folder on its way out, where the system cannot swap two folders in one step).
:func:`remove_stale` removes those whose builder is gone, and puts an ``old`` folder back when
``out`` itself is missing, so that a kill at any instant leaves ``out`` as it was or as it was
meant to be, and nothing else once the next builder starts.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import tempfile
from pathlib import Path

from stripescan.utils.atomic_files import sync_folder
from stripescan.utils.fault_points import reached

PARTIAL, OLD = "partial", "old"

_AT_FDCWD = -100
_RENAME_EXCHANGE = 2  # renameat2(2): swap the two names atomically; Linux 3.15 and later


def staging_folder(out: Path, kind: str = PARTIAL) -> Path:
    """A new empty folder beside ``out``, hidden and named for this process."""
    out.parent.mkdir(parents=True, exist_ok=True)
    prefix = f".{out.name}.{os.getpid()}."
    return Path(tempfile.mkdtemp(prefix=prefix, suffix=f".{kind}", dir=out.parent))


def put_in_place(staging: Path, out: Path) -> None:
    """Make the folder ``staging`` be ``out`` in one step: renamed when ``out`` is absent or an
    empty folder, else the two swapped atomically (renameat2) and the old one removed. Where
    the file system cannot swap, the old folder is first moved aside (an ``old`` staging
    folder, which :func:`remove_stale` puts back if the process dies before the rename)."""
    if not out.exists() or (out.is_dir() and not any(out.iterdir())):
        os.replace(staging, out)
    else:
        try:
            _exchange(staging, out)
        except OSError:
            retired = staging_folder(out, OLD)
            os.replace(out, retired / out.name)
            reached("folder-moved-aside")
            os.replace(staging, out)
            shutil.rmtree(retired)
        else:
            reached("folder-swapped")
            shutil.rmtree(staging)  # now holding the folder it replaced
    sync_folder(out.parent)


def remove_stale(out: Path) -> list[Path]:
    """Remove the staging folders of ``out`` whose process has ended (putting a replaced
    folder back first when ``out`` is missing); return what was removed or put back."""
    pattern = re.compile(rf"\.{re.escape(out.name)}\.(\d+)\.[^/]+\.({PARTIAL}|{OLD})")
    found = []
    if not out.parent.is_dir():
        return found
    for folder in sorted(out.parent.iterdir()):
        match = pattern.fullmatch(folder.name)
        if match is None or not folder.is_dir() or folder.is_symlink():
            continue
        if _alive(int(match.group(1))):
            continue
        kept = folder / out.name
        if match.group(2) == OLD and not out.exists() and kept.is_dir():
            os.replace(kept, out)
        shutil.rmtree(folder)
        found.append(folder)
    return found


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process
    return True


def _exchange(a: Path, b: Path) -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    renameat2 = getattr(libc, "renameat2", None)
    if renameat2 is None:
        raise OSError("renameat2 is not available")
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) != 0:
        errno = ctypes.get_errno()
        raise OSError(errno, os.strerror(errno), str(a), None, str(b))
