"""Output folders written whole under a temporary name, then renamed into place: a replay's
results, and an imported session.

A replay's results are many files; a crash, an interrupt or a second run of the same task must
never leave a folder that holds half of them, or mix two sessions' results. So everything is
written into a fresh sibling folder and put in place in one step only when whole
(``stripescan.utils.staged_folders``: a kill at any instant leaves the old results or the new,
and the next run removes what a killed one left beside them). A folder
already there is replaced only when its ``report.yaml`` says it holds the results of the same
session (by fingerprint); any other non-empty folder is refused before any work starts. A new
session is only ever renamed into a path that does not exist or is an empty folder.
"""

from __future__ import annotations

import datetime
import hashlib
import itertools
import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import yaml

from stripescan.drivers.session.session_format import FRAMES_CSV, SESSION_YAML
from stripescan.utils.staged_folders import put_in_place, remove_stale, staging_folder

REPORT_YAML = "report.yaml"


class OutputConflict(FileExistsError):
    """The output folder holds something a replay of this session must not overwrite."""


def session_fingerprint(session: str | os.PathLike[str]) -> str:
    """A short hex digest of a session's session.yaml and frames.csv: the same for copies of
    one recording wherever they lie, different for any other recording."""
    digest = hashlib.sha256()
    for name in (SESSION_YAML, FRAMES_CSV):
        digest.update((Path(session) / name).read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()[:16]


def check_output(out: Path, fingerprint: str) -> None:
    """Refuse (OutputConflict) an ``out`` that is not empty and not this session's results."""
    if not out.exists():
        return
    if not out.is_dir():
        raise OutputConflict(f"{out}: expected a folder for the results, found a file")
    if not any(out.iterdir()):
        return
    report = out / REPORT_YAML
    try:
        held = yaml.safe_load(report.read_text(encoding="utf-8"))["session"]["fingerprint"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        raise OutputConflict(
            f"{out}: the folder is not empty and holds no stripescan {REPORT_YAML}; "
            "choose another --out or empty it"
        ) from None
    if held != fingerprint:
        raise OutputConflict(
            f"{out}: holds the results of another session (fingerprint {held}, this one "
            f"{fingerprint}); choose another --out or remove it"
        )


def new_dated_folder(parent: Path) -> Path:
    """A new folder in ``parent`` named by the UTC time (``20261218T190512Z``; ``-2``, ``-3``
    … after it when one of that second is there), created exclusively."""
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%SZ")
    parent.mkdir(parents=True, exist_ok=True)
    for k in itertools.count(1):
        folder = parent / (stamp if k == 1 else f"{stamp}-{k}")
        try:
            folder.mkdir()
        except FileExistsError:
            continue
        return folder
    raise AssertionError("unreachable")  # itertools.count never ends


def check_new_folder(out: Path) -> None:
    """Refuse (OutputConflict) an ``out`` that exists and is not an empty folder."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise OutputConflict(f"{out}: exists and is not an empty folder; nothing is overwritten")


def staged_output(out: str | os.PathLike[str], fingerprint: str) -> Iterator[Path]:
    """A new empty folder beside ``out`` to write a replay's results into; when the block
    ends without an exception it becomes ``out`` (replacing this session's earlier results),
    and on an exception it is removed and ``out`` is left as it was."""
    return _staged(Path(out), lambda folder: check_output(folder, fingerprint))


def staged_new_folder(out: str | os.PathLike[str]) -> Iterator[Path]:
    """A new empty folder beside ``out``, which must not exist or be empty, that becomes
    ``out`` when the block ends without an exception and is removed on one."""
    return _staged(Path(out), check_new_folder)


@contextmanager
def _staged(out: Path, check: Callable[[Path], None]) -> Iterator[Path]:
    remove_stale(out)  # what a killed earlier run left beside it
    check(out)
    staging = staging_folder(out)
    try:
        yield staging
        check(out)  # another run may have written there meanwhile
        put_in_place(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
