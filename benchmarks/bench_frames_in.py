"""Frames in at the rate they come: storing, decoding, and files on disk to voxels.

On the bundled Fig. 10 session (184 frames of 640x480, two cameras) and a copy of it stored as
Netpbm by the session writer (the same pixels, ``images: netpbm``):

- Recording: the session writer's whole cost per frame (encoding, the temporary file and its
  fsync, the rename and the folder's fsync, the frames.csv row and its fsync), written as the
  rig writes, camera after camera, in frames/s; the rig needs two cameras at 30 frames/s, so
  the headroom is the rate over 60. PNG is the baseline.
- Decoding: ``SessionReader.read_image`` (file read, check, decode), ms per frame; PNG is the
  baseline.
- Files on disk to voxels: ``triangulate_session`` in frames/s, which reads each sweep's images
  in a thread while the stripes of the sweep before are extracted. The baseline is the same
  triangulation of the PNG session reading each sweep only when it reaches it. The ceiling is
  the triangulation of images already in memory.

Every figure is the median of five runs, page cache warm (the files were just written or read).
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import numpy as np

from benchmarks.figures import Figure
from benchmarks.timing import median_seconds
from stripescan.drivers.session import FrameRecord, SessionReader
from stripescan.workflows.session_triangulation import triangulate_session
from tests.conftest import SESSIONS
from tests.helpers.rewritten import rewrite_session

FIG10 = SESSIONS / "fig10"
RIG_FRAMES_PER_S = 60.0  # two cameras at 30 frames/s
RUNS = 5


class _ReadWhenReached(SessionReader):
    """The baseline reader: each group's images read and decoded when the caller asks for
    them, in the caller's thread."""

    def read_ahead(self, groups: Iterable[Sequence[FrameRecord]]) -> Iterator[dict]:
        for group in groups:
            yield {frame.seq: self.read_image(frame) for frame in group}


class _InMemory(SessionReader):
    """The ceiling: every image decoded once beforehand and served from memory."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        decode = super().read_image
        self._images = {frame.seq: decode(frame) for frame in self.frames}

    def read_image(self, frame: FrameRecord) -> np.ndarray:
        return self._images[frame.seq]


def _recording_rate(
    source: SessionReader, images: list[np.ndarray], folder: Path, kind: str
) -> tuple[float, SessionReader]:
    """Frames/s the writer stores as ``kind``, and the last session it wrote."""
    written: list[Path] = []

    def once() -> None:
        written.append(folder / f"{kind}-{len(written)}")
        rewrite_session(source, written[-1], images=kind, pixels=images)

    seconds = median_seconds(once, RUNS)
    return len(images) / seconds, SessionReader(written[-1])


def _decode_ms(reader: SessionReader) -> float:
    """Each image read, decoded and dropped, as the triangulation does."""

    def decode_all() -> None:
        for frame in reader.frames:
            reader.read_image(frame)

    return 1000 * median_seconds(decode_all, RUNS) / len(reader)


def _voxels_per_s(reader: SessionReader) -> float:
    return len(reader) / median_seconds(lambda: triangulate_session(reader), RUNS)


def run() -> list[Figure]:
    source = SessionReader(FIG10)
    images = [source.read_image(frame) for frame in source.frames]
    with tempfile.TemporaryDirectory() as folder:
        png_rate, png = _recording_rate(source, images, Path(folder), "png")
        netpbm_rate, netpbm = _recording_rate(source, images, Path(folder), "netpbm")
        png_ms, netpbm_ms = _decode_ms(png), _decode_ms(netpbm)
        sizes = {
            kind: np.mean([(reader.path / f.file).stat().st_size for f in reader.frames]) / 1e3
            for kind, reader in (("png", png), ("netpbm", netpbm))
        }
        baseline = _voxels_per_s(_ReadWhenReached(png.path))
        png_in = _voxels_per_s(png)
        netpbm_in = _voxels_per_s(netpbm)
        ceiling = _voxels_per_s(_InMemory(png.path))
    return [
        Figure("record_png_frames_per_s", png_rate, "frames/s", higher_is_better=True),
        Figure("record_png_headroom", png_rate / RIG_FRAMES_PER_S, "x 2 cameras at 30 fps"),
        Figure(
            "record_netpbm_frames_per_s", netpbm_rate, "frames/s", png_rate, higher_is_better=True
        ),
        Figure("record_netpbm_headroom", netpbm_rate / RIG_FRAMES_PER_S, "x 2 cameras at 30 fps"),
        Figure("decode_png_ms", png_ms, "ms/frame"),
        Figure("decode_netpbm_ms", netpbm_ms, "ms/frame", png_ms),
        Figure("image_png_kb", float(sizes["png"]), "kB/frame"),
        Figure("image_netpbm_kb", float(sizes["netpbm"]), "kB/frame"),
        Figure("frames_in_png_read_when_reached", baseline, "frames/s"),
        Figure("frames_in_png", png_in, "frames/s", baseline, higher_is_better=True),
        Figure("frames_in_netpbm", netpbm_in, "frames/s", baseline, higher_is_better=True),
        Figure("frames_in_from_memory", ceiling, "frames/s", baseline, higher_is_better=True),
    ]


if __name__ == "__main__":
    for figure in run():
        print(figure.line())
