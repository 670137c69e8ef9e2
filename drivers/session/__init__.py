"""The recorded session: one on-disk format for captured and simulated stripe images.

The writer, the reader and the shared format live in ``session_writer``, ``session_reader`` and
``session_format``; import them from here. The format is described in docs/session-format.md.
"""

from stripescan.drivers.session.session_format import (
    FORMAT_VERSION,
    CameraSpec,
    FrameRecord,
    SessionFormatError,
)
from stripescan.drivers.session.session_reader import SessionReader
from stripescan.drivers.session.session_writer import SessionWriter

__all__ = [
    "FORMAT_VERSION",
    "CameraSpec",
    "FrameRecord",
    "SessionFormatError",
    "SessionReader",
    "SessionWriter",
]
