"""A context manager over ``open()`` and ``close()``: the devices' and sources' one shape."""

from __future__ import annotations

from types import TracebackType
from typing import Self


class Opened:
    """``with thing:`` calls ``thing.open()`` and, however the block ends, ``thing.close()``."""

    def open(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()
