"""Files written whole or not at all: a reader sees the old file or the new one, never a part.

Each file is written into a new temporary file beside its final name, synced to disk, renamed
over the final name, and the folder synced, so that the rename itself survives a power cut. The
temporary file is hidden (``.NAME.RANDOM.tmp``, or with the suffix a writer needs after it) and
created exclusively: a name someone planted, a symlink among them, is never opened, never
followed and never overwritten. Files get the usual permissions (0666 less the umask). If the
writing fails, the temporary file is removed and the final name keeps what it held.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

TMP_SUFFIX = ".tmp"
"""The end of every temporary file's name (before a writer's own suffix)."""

_CREATE = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | os.O_CLOEXEC


@contextmanager
def atomic_file(path: str | os.PathLike[str]) -> Iterator[BinaryIO]:
    """A binary file to write ``path``'s new content into; see the module docstring."""
    path = Path(path)
    fd, temporary = _create(path, "")
    try:
        with os.fdopen(fd, "wb") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        _replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str = "") -> Iterator[Path]:
    """The name of a new empty file for a writer that takes a file name (Open3D's, which picks
    the format by the name's ending: give it as ``suffix``); when the block ends it becomes
    ``path``, see the module docstring."""
    path = Path(path)
    fd, temporary = _create(path, suffix)
    os.close(fd)
    try:
        yield temporary
        # The writer opened the file by name, perhaps more than once: sync what is there now.
        fd = os.open(temporary, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        _replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` whole or not at all."""
    with atomic_file(path) as handle:
        handle.write(data)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` as UTF-8 with "\\n" line ends, whole or not at all."""
    write_bytes_atomic(path, text.encode("utf-8"))


def _create(path: Path, suffix: str) -> tuple[int, Path]:
    """A new file beside ``path``, created exclusively: its descriptor and name."""
    while True:
        temporary = path.with_name(f".{path.name}.{secrets.token_hex(6)}{TMP_SUFFIX}{suffix}")
        try:
            return os.open(temporary, _CREATE, 0o666), temporary
        except FileExistsError:
            continue  # 48 random bits taken already: draw again


def sync_folder(folder: str | os.PathLike[str]) -> None:
    """Make the renames and creations in ``folder`` durable (fsync of the folder itself)."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _replace(temporary: Path, path: Path) -> None:
    os.replace(temporary, path)
    # Makes the rename itself durable, before anything that names the new file is written.
    sync_folder(path.parent)
