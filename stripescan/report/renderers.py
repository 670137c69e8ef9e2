"""Drawing a report's 3D scene into a 1024 × 768 PNG picture, by Open3D or by matplotlib.

The 3D pictures are drawn by Open3D in a subprocess (:mod:`stripescan.report.render_worker`):
its legacy visualizer in a hidden window, which without a display renders through EGL (on
Mesa's llvmpipe on a machine with no GPU). A process of its own, because a graphics driver that
is missing or broken can abort, crash or hang the process it runs in; when the worker fails,
dies or outlasts :data:`WORKER_TIMEOUT_S` the picture is drawn by matplotlib's mplot3d here
instead. Both draw one :class:`~stripescan.report.view_scene.ViewScene`. :func:`draw_scene`
returns the renderer that made the picture, ``"open3d"`` or ``"matplotlib"``, so that a report
can say so.

Which renderer: the ``renderer`` argument, ``"auto"`` (the default), ``"open3d"`` or
``"matplotlib"``; ``"auto"`` defers to the environment variable :data:`RENDERER_ENV` (the same
three words) and, when that is unset or ``auto`` too, tries Open3D and falls back. Once Open3D
has failed — an error, a crash or a timeout — ``"auto"`` stops trying it for the rest of the
process (see :func:`open3d_unavailable_reason`), so a report of many pictures pays for the
failure once, at most :data:`WORKER_TIMEOUT_S`;
``"open3d"`` always tries and raises :class:`RenderError` on failure.

matplotlib draws through its Agg canvas directly, never pyplot, so drawing changes no
backend; it is imported when first drawn with, so that a worker can be started
(:func:`one_worker`) before anything heavy is loaded. A picture is written whole or not at
all (``utils.atomic_files``), so a crash never leaves half a picture under the final name.
"""

from __future__ import annotations

import json
import logging
import os
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

import stripescan
from stripescan.report.view_scene import (
    AZIM_DEG,
    ELEV_DEG,
    LINE_WIDTH_PX,
    POINT_SIZE_PX,
    ViewScene,
)
from stripescan.utils.atomic_files import atomic_file, write_bytes_atomic

if TYPE_CHECKING:
    from matplotlib.figure import Figure

RendererName = Literal["open3d", "matplotlib"]
RendererChoice = Literal["auto", "open3d", "matplotlib"]

RENDERER_ENV = "STRIPESCAN_RENDERER"
"""Environment variable that ``renderer="auto"`` defers to: auto, open3d or matplotlib."""
WORKER_TIMEOUT_S = 10.0
"""How long (s) the Open3D worker may take over a picture before it is killed and the picture
drawn by matplotlib. A worker's first picture takes 1.5 s (most of it starting Python and
Open3D), 4 s at worst with both cores of a 2-core machine busy, so this leaves room for a
cold disk cache;
one attempt only, since a worker this slow means a machine too busy for a second one to do
better, and ``"auto"`` then tries Open3D no more, so a report loses at most this much."""

_log = logging.getLogger(__name__)

_CHOICES = ("auto", "open3d", "matplotlib")
SCENE = "scene"  # a worker's request to draw a ViewScene
CHARTS = ("stripe_figure", "error_figure")  # the 2D pictures a worker draws, by function name
WIDTH_PX, HEIGHT_PX, DPI = 1024, 768, 100
# Where the 3D view goes in the picture (px from the lower-left corner: left, bottom, width,
# height): the title above it, the legend to its right, the caption below.
_VIEW_BOX_PX = (16, 40, 784, 660)

_open3d_failure: str | None = None
_sharing = False  # inside a one_worker block
_shared: _Worker | None = None  # that block's worker, once started
_let_go: list[_Worker] = []  # that block's workers told no more requests will come


class RenderError(RuntimeError):
    """Open3D could not make a picture: its worker failed, died or timed out."""


def open3d_unavailable_reason() -> str | None:
    """Why Open3D failed in this process, or None when it has not (yet) failed."""
    return _open3d_failure


def draw_scene(path: str | Path, scene: ViewScene, renderer: str) -> RendererName:
    """Draw ``scene`` into PNG ``path`` with the renderer chosen; return the one that drew it."""
    return draw_later(path, scene, renderer).result()


def draw_later(path: str | Path, scene: ViewScene, renderer: str) -> Drawing:
    """Start drawing ``scene`` into PNG ``path`` with the renderer chosen: by Open3D, the
    picture is made by the worker (that of the open :func:`one_worker` block, else one of its
    own) while this process goes on; by matplotlib, here and now. The picture is in place
    once the Drawing's ``result()`` has returned the renderer that drew it."""
    global _shared
    choice = _choice(renderer)

    def here() -> RendererName:
        return compose_picture(path, scene, None)

    if not len(scene.vertices_mm()) or not (
        choice == "open3d" or (choice == "auto" and _open3d_failure is None)
    ):
        return Drawing(path, here)
    if _sharing:
        _shared = _shared or _Worker()
        worker, own = _shared, False
    else:
        worker, own = _Worker(), True
    job = worker.submit(SCENE, scene.write, {})
    return Drawing(path, here, (worker, job, "open3d"), must=choice == "open3d", own=own)


def chart_later(path: str | Path, chart: str, **arguments: object) -> Drawing:
    """Start drawing the 2D picture ``chart`` (a name of :data:`CHARTS`) of ``arguments``
    into PNG ``path``: by the running worker of the open :func:`one_worker` block, which
    has matplotlib loaded, else here and now. Arrays go to the worker as arrays, the rest as
    JSON."""

    def here() -> RendererName:
        from stripescan.report import pictures

        return getattr(pictures, chart)(path, **arguments)

    if chart not in CHARTS:
        raise ValueError(f"chart must be one of {CHARTS}, got {chart!r}")
    if _shared is None:
        return Drawing(path, here)
    arrays = {key: value for key, value in arguments.items() if isinstance(value, np.ndarray)}
    values = {key: value for key, value in arguments.items() if key not in arrays}
    job = _shared.submit(chart, lambda file: np.savez(file, **arrays), values)
    return Drawing(path, here, (_shared, job, "matplotlib"))


class Drawing:
    """A picture being drawn (see :func:`draw_later`): drawn ``here`` at once, or asked of a
    worker as ``job`` (the worker, the picture's number, and the renderer its picture counts
    as), and drawn here after all when the worker fails, unless it ``must`` be the worker's
    (Open3D asked for by name). ``own``: the worker is the picture's alone."""

    def __init__(
        self,
        path: str | Path,
        here: Callable[[], RendererName],
        job: tuple[_Worker, int, RendererName] | None = None,
        *,
        must: bool = False,
        own: bool = False,
    ) -> None:
        self._path, self._here, self._job, self._must, self._own = Path(path), here, job, must, own
        self._used = here() if job is None else None

    def result(self) -> RendererName:
        """The renderer that drew the picture, once it is in place; RenderError when the
        worker had to draw it and failed."""
        global _open3d_failure, _shared
        if self._used is not None:
            return self._used
        worker, number, renderer = self._job
        try:
            picture = worker.picture(number)
        except RenderError as err:
            _open3d_failure = str(err)
            if worker is _shared:
                _shared = None
            if self._must:
                raise
            # "auto" tries Open3D no more after this, so this is said once per process.
            _log.warning("Open3D cannot render here (%s); drawing with matplotlib", err)
            self._used = self._here()
        else:
            write_bytes_atomic(self._path, picture)
            self._used = renderer
        finally:
            if self._own:
                worker.close()
        return self._used


def compose_picture(path: str | Path, scene: ViewScene, image: np.ndarray | None) -> RendererName:
    """Write PNG ``path``: ``scene``'s title, legend and caption round ``image``, its Open3D
    picture for the view box, or with None round matplotlib's drawing of it; return which
    drew the scene."""
    used: RendererName = "matplotlib" if image is None else "open3d"
    fig = new_figure(scene.title)
    left, bottom, width, height = _VIEW_BOX_PX
    box = (left / WIDTH_PX, bottom / HEIGHT_PX, width / WIDTH_PX, height / HEIGHT_PX)
    if len(scene.vertices_mm()) == 0:
        fig.text(box[0] + box[2] / 2, box[1] + box[3] / 2, scene.note, ha="center", fontsize=20)
    else:
        if image is None:
            _draw_mplot3d(fig, box, scene)
        else:
            fig.figimage(image, xo=left, yo=bottom, origin="upper")
        low, high = scene.bounds_mm()
        extent = ", ".join(
            f"{axis} {lo:.0f}…{hi:.0f}" for axis, lo, hi in zip("xyz", low, high, strict=True)
        )
        fig.text(
            0.5,
            0.015,
            f"world frame, mm: {extent}; orthographic view from azimuth {AZIM_DEG:g}°, "
            f"elevation {ELEV_DEG:g}°; drawn by {used}",
            ha="center",
            fontsize=9,
            color="#505050",
        )
        if scene.note:
            fig.text(0.5, 0.905, scene.note, ha="center", fontsize=11, color="#a00000")
    from matplotlib.patches import Patch

    handles = [Patch(facecolor=colour, label=label) for colour, label in scene.legend]
    if handles:
        fig.legend(handles=handles, loc="center right", frameon=False)
    save_figure(fig, path)
    return used


def open3d_view_size() -> tuple[int, int]:
    """The (width, height) px of the Open3D picture a 3D picture's view box holds."""
    return _VIEW_BOX_PX[2], _VIEW_BOX_PX[3]


def _choice(renderer: str) -> str:
    """The renderer to use: ``renderer``, or for ``"auto"`` the environment's choice."""
    if renderer not in _CHOICES:
        raise ValueError(f"renderer must be one of {_CHOICES}, got {renderer!r}")
    if renderer != "auto":
        return renderer
    chosen = os.environ.get(RENDERER_ENV, "").strip().lower() or "auto"
    if chosen not in _CHOICES:
        raise ValueError(f"{RENDERER_ENV} must be one of {_CHOICES}, got {chosen!r}")
    return chosen


@contextmanager
def one_worker(start_for: str | None = None) -> Iterator[None]:
    """Within the block, the Open3D pictures are drawn by one worker process, started for the
    first of them and stopped when the block ends: a report pays for starting Python and
    Open3D once, not once a picture. Where the pictures are to be drawn by renderer
    ``start_for`` and that would try Open3D, it starts at once instead, so that its import
    runs beside the work before the pictures. A block inside another shares the outer one's
    worker."""
    global _sharing, _shared
    if _sharing:
        yield
        return
    _sharing = True
    try:
        choice = None if start_for in (None, "none") else _choice(start_for)
        if choice == "open3d" or (choice == "auto" and _open3d_failure is None):
            _shared = _Worker()
        yield
    finally:
        for worker in [*_let_go, *([] if _shared is None else [_shared])]:
            worker.close()
        _let_go.clear()
        _sharing, _shared = False, None


def let_worker_go() -> None:
    """Tell the worker of the open :func:`one_worker` block that no more pictures will come:
    it draws those asked for and ends, beside what this process does next, instead of at the
    block's end. A picture asked for after this starts another worker."""
    global _shared
    if _shared is not None:
        _shared.end_of_requests()
        _let_go.append(_shared)
        _shared = None


class _Worker:
    """One render worker process (:mod:`stripescan.report.render_worker`), its scratch folder
    (the scene files, the pictures, its stderr, and the core file of a crash) and its pipes.
    Pictures are asked for in turn and answered in the same order."""

    def __init__(self) -> None:
        self._folder = tempfile.TemporaryDirectory(prefix="stripescan-render-")
        folder = Path(self._folder.name)
        self._asked = self._answered = 0
        self._failure: str | None = None
        self._stderr = open(folder / "stderr.txt", "w+", encoding="utf-8", errors="replace")  # noqa: SIM115 - closed in close()
        # The worker imports this very copy of the package, so that both agree on the scene file.
        env = dict(os.environ)
        package_root = str(Path(stripescan.__file__).resolve().parents[1])
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [package_root, env.get("PYTHONPATH")]))
        self._process = subprocess.Popen(
            [sys.executable, "-m", "stripescan.report.render_worker"],
            cwd=folder,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            bufsize=0,
        )
        self._unread = b""  # what the worker answered beyond the answers taken

    def submit(self, draw: str, write_arrays: Callable[[Path], None], values: dict) -> int:
        """Ask for picture ``draw`` (:data:`SCENE` or a chart's name) of the arrays that
        ``write_arrays`` writes to the file it is given and the JSON ``values``; returns its
        number for :meth:`picture`."""
        self._asked += 1
        folder = Path(self._folder.name)
        arrays = folder / f"{self._asked}.npz"
        write_arrays(arrays)
        picture = str(folder / f"{self._asked}.png")
        request = {"draw": draw, "arrays": str(arrays), "values": values, "picture": picture}
        if self._failure is None:
            try:
                self._process.stdin.write(json.dumps(request).encode() + b"\n")
            except OSError:
                pass  # it has died: what it said is read when its answer is awaited
        return self._asked

    def end_of_requests(self) -> None:
        """Close the worker's input: it ends once it has answered what it was asked."""
        with suppress(OSError):
            self._process.stdin.close()

    def picture(self, job: int) -> bytes:
        """The PNG bytes of picture ``job``, once the worker has drawn it and those asked for
        before; RenderError when it fails, dies or takes longer than :data:`WORKER_TIMEOUT_S`
        over any of them (it is stopped then, and answers nothing more)."""
        while self._answered < job and self._failure is None:
            answer = self._answer()
            if answer is None:
                self._failure = f"render worker timed out after {WORKER_TIMEOUT_S:g} s"
                self.close(kill=True)
            elif answer == b"ok":
                self._answered += 1
            else:
                self._failure = self._ended()
        if self._answered < job:
            raise RenderError(self._failure)
        folder = Path(self._folder.name)
        picture = folder / f"{job}.png"
        try:
            data = picture.read_bytes()
        except OSError as err:
            raise RenderError(f"render worker wrote no picture: {err}") from err
        picture.unlink()
        (folder / f"{job}.npz").unlink(missing_ok=True)
        return data

    def _answer(self) -> bytes | None:
        """The worker's next answer line, b"" when it has ended, None when none came within
        :data:`WORKER_TIMEOUT_S`. Read unbuffered, as answers pile up while the replay goes
        on and a buffered reader would hold them where waiting on the pipe cannot see them."""
        deadline = time.monotonic() + WORKER_TIMEOUT_S
        with selectors.DefaultSelector() as selector:
            selector.register(self._process.stdout, selectors.EVENT_READ)
            while b"\n" not in self._unread:
                if not selector.select(max(0.0, deadline - time.monotonic())):
                    return None
                chunk = os.read(self._process.stdout.fileno(), 4096)
                if not chunk:
                    return b""
                self._unread += chunk
        line, _, self._unread = self._unread.partition(b"\n")
        return line.strip()

    def _ended(self) -> str:
        """How the worker ended, with the last line it wrote to stderr."""
        try:
            status = self._process.wait(timeout=WORKER_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.close(kill=True)
            return "render worker gave no answer and did not end"
        self._stderr.seek(0)
        said = next((line for line in reversed(self._stderr.readlines()) if line.strip()), "")
        said = said.strip()
        if status < 0:
            try:
                how = f"killed by {signal.Signals(-status).name}"
            except ValueError:
                how = f"killed by signal {-status}"
            return f"render worker {how}: {said}".rstrip(": ")
        return f"render worker exited with status {status}: {said}".rstrip(": ")

    def close(self, *, kill: bool = False) -> None:
        """Stop the worker (at the end of its input; killed if it does not end at once, or
        with ``kill``) and remove its folder; pictures not yet answered are not drawn."""
        self._failure = self._failure or "render worker stopped before it answered"
        if kill:
            self._process.kill()
        if self._process.poll() is None:
            try:
                self._process.stdin.close()
                self._process.wait(timeout=2.0)
            except (OSError, subprocess.TimeoutExpired):
                self._process.kill()
                self._process.wait()
        for pipe in (self._process.stdin, self._process.stdout):
            with suppress(OSError):
                pipe.close()
        self._stderr.close()
        self._folder.cleanup()


def _draw_mplot3d(fig: Figure, box: tuple[float, float, float, float], scene: ViewScene) -> None:
    """Draw ``scene`` with mplot3d into the figure's ``box`` (fractions: left, bottom, w, h)."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    left, bottom, width, height = box
    # A little narrower than the box, so that the z axis's label clears the legend.
    ax = fig.add_axes((left, bottom, 0.94 * width, height), projection="3d", computed_zorder=False)
    ax.set_proj_type("ortho")
    ax.view_init(elev=ELEV_DEG, azim=AZIM_DEG)
    # One collection for all faces, which mplot3d depth-sorts among themselves; lines and dots
    # go on top, as the edges and nodes of a model are meant to be seen.
    polygons = [*scene.quads_mm, *scene.triangles_mm]
    if polygons:
        colours = np.concatenate([scene.quad_rgb, scene.triangle_rgb])
        # Edges in the face colour close the hairline gaps antialiasing leaves between faces.
        faces = Poly3DCollection(polygons, facecolors=colours, edgecolors=colours, linewidths=0.3)
        faces.set_zorder(1)
        ax.add_collection3d(faces)
    points_per_px = 72.0 / DPI
    if len(scene.segments_mm):
        lines = Line3DCollection(
            scene.segments_mm, colors=scene.segment_rgb, linewidths=LINE_WIDTH_PX * points_per_px
        )
        lines.set_zorder(2)
        ax.add_collection3d(lines)
    if len(scene.points_mm):
        ax.scatter(
            *scene.points_mm.T,
            c=scene.point_rgb,
            s=(POINT_SIZE_PX * points_per_px) ** 2,
            depthshade=False,
            edgecolors="none",
            zorder=3,
        )
    low, high = scene.bounds_mm()
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_zlim(low[2], high[2])
    ax.set_box_aspect(tuple(high - low))
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")


def new_figure(title: str) -> Figure:
    """A blank 1024 × 768 px figure on an Agg canvas, titled."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(WIDTH_PX / DPI, HEIGHT_PX / DPI), dpi=DPI, facecolor="white")
    FigureCanvasAgg(fig)
    fig.suptitle(title, fontsize=14, y=0.975)
    return fig


def save_figure(fig: Figure, path: str | Path) -> None:
    """Write ``fig`` as PNG ``path``, whole or not at all."""
    with atomic_file(path) as file:
        fig.savefig(file, format="png", dpi=DPI)
