"""Draw the 3D pictures of :mod:`stripescan.report.pictures` with Open3D, in a process of its
own that serves one picture after another: ``python -m stripescan.report.render_worker``, each
request a line of JSON on stdin (see :func:`main`), each answered ``ok`` on a line of stdout
once the picture is written; it draws the 2D charts of a report too, so that the process that
asks for them need not load matplotlib.

The scene arrives as an ``np.savez`` file of plain arrays (never pickles,
:class:`~stripescan.report.view_scene.ViewScene`) holding already-shaded geometry in the world
frame (mm), drawn unlit so the colours come out exactly as given, in an orthographic view
(:func:`render`, which takes the arrays below). A worker that ends before it answers (an error,
death by a signal) wrote no picture, and the parent, which kills a worker that takes too long,
draws the picture with matplotlib instead.

It draws with Open3D's legacy visualizer in a hidden window, which with no display renders
through an EGL offscreen context: on a machine with no GPU that is Mesa's llvmpipe, and the
picture is the same to the pixel from run to run. Measured here (Open3D 0.20, Mesa 22.3, 2
cores, the other core kept busy by a CPU-bound process) over 200 runs in fresh processes, half
of a scene of 6,140 voxels over a CAD mesh of 2,400 triangles and half of a 250-node model: no
freeze or failure; 1.5 s a picture (median; 2.8 s 95th percentile, 4.0 s the slowest), of
which 1.1–1.2 s is importing Open3D and 0.05–0.2 s drawing. Without the busy process (100
runs more): 1.5 s, 1.7 s at most. One picture per scene, bit for bit, over all runs. Open3D's
newer renderer (Filament, on Mesa's Vulkan lavapipe there) was dropped for it: its first frame
froze for minutes in about 12 % of runs (1.2 % after an empty frame first), and over the same
two scenes it took 50–86 s for the model and more than 90 s for the voxels.

The environment variable :data:`FAULT_ENV` makes the worker fail on purpose — ``exit``
(status 1), ``abort`` (SIGABRT, as a broken graphics driver may) or ``hang`` — so tests can
drive the parent's fallback without a broken machine.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Mapping, Sequence

import numpy as np

FAULT_ENV = "STRIPESCAN_RENDER_WORKER_FAULT"
"""Set to ``exit``, ``abort`` or ``hang`` to make the worker fail deliberately (for tests)."""

# The scene file's arrays; every one is present, geometry arrays possibly with zero rows.
QUADS_MM = "quads_mm"  # (Q, 4, 3) float64 corners of each quad, in order round it (mm, world)
QUAD_RGB = "quad_rgb"  # (Q, 3) float64 colour 0…1 of each quad
TRIANGLES_MM = "triangles_mm"  # (T, 3, 3) float64 corners of each triangle (mm, world)
TRIANGLE_RGB = "triangle_rgb"  # (T, 3)
SEGMENTS_MM = "segments_mm"  # (S, 2, 3) float64 ends of each line segment (mm, world)
SEGMENT_RGB = "segment_rgb"  # (S, 3)
POINTS_MM = "points_mm"  # (P, 3) float64 dots (mm, world)
POINT_RGB = "point_rgb"  # (P, 3)
CENTRE_MM = "centre_mm"  # (3,) the point looked at (mm, world)
VIEW_DIR = "view_dir"  # (3,) unit vector from the centre towards the eye (world)
UP = "up"  # (3,) unit vector that points up in the picture (world)
HALF_SIZE_MM = "half_size_mm"  # (2,) half the width and height the picture covers (mm)
DEPTH_MM = "depth_mm"  # () radius (mm) of a sphere round the centre holding all the geometry
SIZE_PX = "size_px"  # (2,) int width and height of the picture (px)
LINE_WIDTH_PX = "line_width_px"  # () width of the segments (px)
POINT_SIZE_PX = "point_size_px"  # () side of the dots (px)

_BACKGROUND_RGB = (1.0, 1.0, 1.0)
# Segments and dots are drawn nudged towards the eye by this fraction of the scene depth (and
# twice that), so that edges lying on the patches they bound win the depth test instead of
# flickering through them; the view is orthographic, so the nudge moves nothing sideways.
_NUDGE = 0.002


def render(scene: Mapping[str, np.ndarray]) -> np.ndarray:
    """The (H, W, 3) uint8 RGB picture of ``scene`` (arrays under the keys above)."""
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    width, height = (int(v) for v in scene[SIZE_PX])
    view_dir = np.asarray(scene[VIEW_DIR], dtype=np.float64)
    centre = np.asarray(scene[CENTRE_MM], dtype=np.float64)
    depth = float(scene[DEPTH_MM])
    half_w, half_h = (float(v) for v in scene[HALF_SIZE_MM])
    nudge = _NUDGE * depth * view_dir

    quads = np.asarray(scene[QUADS_MM], dtype=np.float64).reshape(-1, 4, 3)
    quad_rgb = np.asarray(scene[QUAD_RGB], dtype=np.float64).reshape(-1, 3)
    segments = np.asarray(scene[SEGMENTS_MM], dtype=np.float64).reshape(-1, 2, 3)
    # Each segment becomes a ribbon facing the eye, as wide in mm as the line is to be in
    # pixels: OpenGL's core profile promises no line wider than one pixel.
    side = np.cross(segments[:, 1] - segments[:, 0], view_dir)
    length = np.linalg.norm(side, axis=1, keepdims=True)
    half_line_mm = 0.5 * float(scene[LINE_WIDTH_PX]) * 2.0 * half_w / width
    side = np.divide(side, length, out=np.zeros(side.shape), where=length > 0) * half_line_mm
    ribbons = np.stack(
        [
            segments[:, 0] - side,
            segments[:, 1] - side,
            segments[:, 1] + side,
            segments[:, 0] + side,
        ],
        axis=1,
    )
    quads = np.concatenate([quads, ribbons + nudge])
    quad_rgb = np.concatenate([quad_rgb, np.asarray(scene[SEGMENT_RGB]).reshape(-1, 3)])
    # Each quad splits into two triangles along its 0–2 diagonal.
    split = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    triangles = np.concatenate([np.asarray(scene[TRIANGLES_MM]).reshape(-1, 3, 3), split])
    triangle_rgb = np.concatenate(
        [np.asarray(scene[TRIANGLE_RGB]).reshape(-1, 3), np.tile(quad_rgb, (2, 1))]
    )
    points = np.asarray(scene[POINTS_MM], dtype=np.float64).reshape(-1, 3)

    vis = o3d.visualization.Visualizer()
    # Hidden, with no display, Open3D renders through an EGL offscreen context (Mesa's
    # llvmpipe here); it says False where it finds neither.
    if not vis.create_window(visible=False, width=width, height=height):
        raise RuntimeError("Open3D could open no hidden window (no display and no EGL)")
    try:
        option = vis.get_render_option()
        option.background_color = np.asarray(_BACKGROUND_RGB)
        # Unlit, so the colours come out exactly as given; both sides, since a GNG patch has
        # no outside and its triangles wind either way.
        option.light_on = False
        option.mesh_show_back_face = True
        option.point_size = float(scene[POINT_SIZE_PX])
        # All faces in one mesh and all dots in one cloud: the visualizer draws its geometries
        # in no fixed order, which would decide ties in the depth test differently from run to
        # run, while within one geometry they are drawn in order.
        if len(triangles):
            # Every triangle gets vertices of its own, so that each keeps its flat shaded colour.
            mesh = o3d.geometry.TriangleMesh(
                o3d.utility.Vector3dVector(triangles.reshape(-1, 3)),
                o3d.utility.Vector3iVector(np.arange(3 * len(triangles)).reshape(-1, 3)),
            )
            mesh.vertex_colors = o3d.utility.Vector3dVector(np.repeat(triangle_rgb, 3, axis=0))
            vis.add_geometry(mesh)
        if len(points):
            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points + 2 * nudge))
            cloud.colors = o3d.utility.Vector3dVector(np.asarray(scene[POINT_RGB]).reshape(-1, 3))
            vis.add_geometry(cloud)
        # The view's scale is the zoom times the largest side of the box bounding every
        # geometry added. A line set with points but no lines draws nothing and sets that box
        # to the cube of side 2 × depth round the centre, whatever the geometry's extent (a
        # lone node has none).
        frame = o3d.geometry.LineSet(
            o3d.utility.Vector3dVector(np.stack([centre - depth, centre + depth])),
            o3d.utility.Vector2iVector(np.zeros((0, 2), dtype=np.int32)),
        )
        vis.add_geometry(frame)
        view = vis.get_view_control()
        # The narrowest field of view (5°) is Open3D's sign for an orthographic projection,
        # of half height zoom × the box's largest side.
        view.change_field_of_view(-90.0)
        view.set_front(view_dir)
        view.set_lookat(centre)
        view.set_up(np.asarray(scene[UP], dtype=np.float64))
        view.set_zoom(half_h / (2.0 * depth))
        buffer = np.asarray(vis.capture_screen_float_buffer(do_render=True))
    finally:
        vis.destroy_window()
    # The frame buffer holds 8 bits a channel, so rounding gives back its bytes exactly.
    return np.ascontiguousarray(np.rint(buffer * 255.0), dtype=np.uint8)


def main(argv: Sequence[str] | None = None) -> int:
    """Serve pictures: per line on stdin, a JSON object saying what to ``draw`` (``scene``: a
    :class:`ViewScene` file as ``arrays``, drawn by Open3D within the picture's title, legend
    and caption; or a 2D chart of :data:`renderers.CHARTS`, its arrays in ``arrays`` and its
    other arguments in ``values``) and the ``picture`` to write; draw it and answer ``ok`` on
    a line of stdout; 0 at the end of the input. Open3D and matplotlib are imported once, at
    the start."""
    args = sys.argv[1:] if argv is None else list(argv)
    if args:
        print("usage: python -m stripescan.report.render_worker < REQUESTS", file=sys.stderr)
        return 2
    # Loaded before the first request, which a parent that starts the worker early has not
    # sent yet: the imports, most of a picture's time, run beside the parent's work.
    import open3d  # noqa: F401
    from matplotlib.figure import Figure  # noqa: F401

    from stripescan.report import pictures
    from stripescan.report.renderers import CHARTS, SCENE, compose_picture, open3d_view_size
    from stripescan.report.view_scene import ViewScene

    for line in sys.stdin:
        fault = os.environ.get(FAULT_ENV, "")
        if fault == "exit":
            print(f"render_worker: failing on purpose ({FAULT_ENV}=exit)", file=sys.stderr)
            return 1
        if fault == "abort":
            os.abort()
        if fault == "hang":
            time.sleep(3600.0)
        request = json.loads(line)
        draw, picture = request["draw"], request["picture"]
        if draw == SCENE:
            scene = ViewScene.read(request["arrays"])
            compose_picture(picture, scene, render(scene.worker_arrays(open3d_view_size())))
        elif draw in CHARTS:
            with np.load(request["arrays"], allow_pickle=False) as data:
                arrays = {key: data[key] for key in data.files}
            getattr(pictures, draw)(picture, **arrays, **request["values"])
        else:
            raise ValueError(f"render_worker: no picture {draw!r}")
        print("ok", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
