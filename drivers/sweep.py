"""The scanning rig in motion: one sweep is the ambient frame, then each laser in turn, or
(``together``) every laser at once.

For every step of a sweep the rig sets the lasers (all off for the ambient frame, else exactly
one on, or all of them), tells the cameras when the light changed so they drop stale frames,
lets the light settle, grabs every camera back to back, retrieves the images, asks the board
whether the lasers are still on (so that a frame is labelled a laser frame only when the board
says it was lit), and switches the lasers off again before anything is written: a laser is on
only while frames are being taken.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass

from stripescan.drivers.boards.laser_board import BoardError, LaserBoard
from stripescan.drivers.cameras.camera import Camera, CameraError, Frame
from stripescan.drivers.pose_sources import Pose, PoseSource
from stripescan.drivers.session.session_format import (
    ALL_LASERS,
    AMBIENT_LASER,
    SessionFormatError,
)
from stripescan.drivers.session.session_writer import SessionWriter


@dataclass(frozen=True)
class SweepFrame:
    """One captured image with the laser that was on (-1: none, -2: all the sweep's) and
    T_world_flange (mm, xyzw)."""

    frame: Frame
    sweep: int
    laser: int
    pose: Pose


class Sweeper:
    """Cameras, a laser board and a pose source, run together as sweeps.

    ``lasers`` are the board's laser ids in the order a sweep switches them; ``settle_s`` is
    the wait after a switch before grabbing (s), for the diode and the camera's current
    exposure; ``interval_s`` the least time between the starts of two sweeps (s). With
    ``together`` a sweep takes one frame per camera with all of ``lasers`` on at once (laser
    -2) instead of one per laser. The cameras, board and pose source are opened and closed by
    the caller.
    """

    def __init__(
        self,
        cameras: Sequence[Camera],
        board: LaserBoard,
        poses: PoseSource,
        *,
        lasers: Sequence[int],
        settle_s: float = 0.03,
        interval_s: float = 0.0,
        together: bool = False,
    ) -> None:
        if not cameras:
            raise ValueError("Sweeper: at least one camera is needed")
        ids = [camera.id for camera in cameras]
        if len(set(ids)) != len(ids):
            raise ValueError(f"Sweeper: camera ids must be distinct, got {ids}")
        unknown = [laser for laser in lasers if laser not in board.lasers]
        if unknown:
            raise ValueError(f"Sweeper: lasers {unknown} are not on the board {board.lasers}")
        if settle_s < 0 or interval_s < 0:
            raise ValueError("Sweeper: settle_s and interval_s are times (s) >= 0")
        self.cameras = tuple(cameras)
        self.board = board
        self.poses = poses
        self.steps = (AMBIENT_LASER, ALL_LASERS) if together else (AMBIENT_LASER, *lasers)
        self._together_mask = sum(1 << laser for laser in lasers)
        self.settle_s = settle_s
        self.interval_s = interval_s

    def capture(
        self, sweep: int, laser: int, cameras: Iterable[Camera] | None = None
    ) -> list[SweepFrame]:
        """Take one frame per camera with ``laser`` on (-1: all off, -2: all of the sweep's
        lasers on); the lasers are off after.

        Returns SweepFrames in camera order. Any failure switches the lasers off before it
        propagates.
        """
        chosen = self.cameras if cameras is None else tuple(cameras)
        try:
            if laser == ALL_LASERS:
                self.board.set_mask(self._mask_of(laser))
            else:
                self.board.set_laser(laser)
            switched_ns = time.monotonic_ns()
            for camera in self.cameras:
                camera.lighting_changed(laser, switched_ns)
            if self.settle_s:
                time.sleep(self.settle_s)
            # Grab every camera before decoding any, so their exposures are as close as can be.
            for camera in chosen:
                camera.grab()
            frames = [camera.retrieve() for camera in chosen]
            if laser != AMBIENT_LASER:
                self._check_still_on(laser)
        finally:
            if laser != AMBIENT_LASER:
                self.board.all_off()
        return [SweepFrame(frame, sweep, laser, self.poses.pose_at(frame.t_ns)) for frame in frames]

    def _mask_of(self, laser: int) -> int:
        """The board's laser mask with ``laser`` on (-2: all of the sweep's lasers)."""
        return self._together_mask if laser == ALL_LASERS else 1 << laser

    def _check_still_on(self, laser: int) -> None:
        """The board's own state after the frames: ``laser`` still on, so on through their
        exposures (a laser the board switched off stays off until commanded); BoardError
        else, so that no frame taken in the dark is labelled a laser frame."""
        state = self.board.status()
        if not state.armed or state.mask != self._mask_of(laser):
            which = "the lasers were" if laser == ALL_LASERS else f"laser {laser} was"
            raise BoardError(
                f"{which} not on when the frames had been taken (the board reports "
                f"armed {state.armed}, mask {state.mask}, fault {state.fault}): the settle time "
                "plus the exposure must stay within the board's max_on_ms"
            )

    def sweep(
        self, sweep: int, done: frozenset[tuple[int, str, int]] = frozenset()
    ) -> Iterator[SweepFrame]:
        """The frames of sweep number ``sweep``, step by step, except those already ``done``.

        ``done`` holds (sweep, camera, laser) of frames already recorded. A generator: each
        step is captured when the previous step's frames have been consumed, so a caller that
        writes them does so with the lasers off.
        """
        for laser in self.steps:
            missing = [c for c in self.cameras if (sweep, c.id, laser) not in done]
            if missing:
                yield from self.capture(sweep, laser, missing)

    def _write(self, writer: SessionWriter, taken: SweepFrame) -> None:
        """Write one frame; an image the session refuses (a size or format the camera was not
        configured for) is the camera failing, not bad input."""
        try:
            writer.write_frame(
                taken.frame.image,
                sweep=taken.sweep,
                camera=taken.frame.camera,
                laser=taken.laser,
                t_ns=taken.frame.t_ns,
                exposure_us=taken.frame.exposure_us,
                pose=taken.pose,
                t_realtime_ns=taken.frame.t_realtime_ns,
            )
        except SessionFormatError as error:
            if error.field != "image":
                raise
            raise CameraError(f"camera {taken.frame.camera!r} gave a bad frame: {error}") from error

    def record(
        self,
        writer: SessionWriter,
        sweeps: int,
        progress: Callable[[int, int], None] | None = None,
        before_sweep: Callable[[int], None] | None = None,
        after_sweep: Callable[[int], None] | None = None,
    ) -> int:
        """Record sweeps 0 … ``sweeps``-1 into ``writer``, skipping frames it already holds.

        Returns the number of frames written now; ``progress(done, total)`` is called after
        every sweep, skipped ones included; ``before_sweep(sweep)`` before each sweep that is
        taken (moving the robot there) and ``after_sweep(sweep)`` once its frames are written
        (updating a model), both with every laser off.
        """
        written = 0
        done = writer.recorded
        next_start = time.monotonic()
        for sweep in range(sweeps):
            if not all((sweep, c.id, laser) in done for c in self.cameras for laser in self.steps):
                if before_sweep is not None:
                    before_sweep(sweep)
                time.sleep(max(0.0, next_start - time.monotonic()))
                next_start = time.monotonic() + self.interval_s
                for taken in self.sweep(sweep, done):
                    self._write(writer, taken)
                    written += 1
                if after_sweep is not None:
                    after_sweep(sweep)
            if progress is not None:
                progress(sweep + 1, sweeps)
        return written
