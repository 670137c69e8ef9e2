"""The report's pictures: valid 1024 × 768 PNGs with something in them, drawn by Open3D in a
worker process or by matplotlib when the worker fails, dies or hangs, written atomically, and
made even of an empty scan."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure

from stripescan.calibration.rig_calibration import load_rig_calibration
from stripescan.config.replay_config import ReplayConfig
from stripescan.drivers.session import SessionReader
from stripescan.report import pictures, render_worker, renderers
from stripescan.report.replay_pictures import example_stripe
from stripescan.triangulation.stripes import REJECT_NAMES

WIDTH, HEIGHT = 1024, 768


@pytest.fixture(autouse=True)
def _clean_renderer_state(monkeypatch: pytest.MonkeyPatch) -> None:
    # Each test starts from a process where Open3D has not failed, whatever the last one did.
    monkeypatch.setattr(renderers, "_open3d_failure", None)
    monkeypatch.delenv(renderers.RENDERER_ENV, raising=False)
    monkeypatch.delenv(render_worker.FAULT_ENV, raising=False)


@pytest.fixture
def no_worker(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if anything starts a subprocess."""

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("no worker process should have been started")

    monkeypatch.setattr(subprocess, "Popen", refuse)


def _block(low: tuple[int, int, int], high: tuple[int, int, int]) -> np.ndarray:
    """Voxel indices (N, 3) of the box of voxels low … high − 1."""
    axes = [np.arange(a, b) for a, b in zip(low, high, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _centres(ijk: np.ndarray) -> np.ndarray:
    return (ijk + 0.5) * 10.0


FLOOR = _block((0, 0, 0), (20, 15, 1))
BLOCKS = [
    _block((2, 2, 1), (7, 6, 6)),
    _block((12, 8, 1), (17, 12, 4)),
    _block((3, 10, 1), (6, 13, 3)),
]
OBSTACLES = _centres(np.concatenate(BLOCKS))
CLUSTER = np.concatenate([np.full(len(b), i) for i, b in enumerate(BLOCKS)])


def _sheet(offset_mm: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 5 × 4 grid of nodes 15 mm apart, triangulated: nodes, edges, triangles."""
    u, v = np.meshgrid(np.arange(5), np.arange(4), indexing="ij")
    nodes = np.stack([u * 15.0, v * 15.0, np.zeros_like(u, float)], -1).reshape(-1, 3) + offset_mm
    index = np.arange(20).reshape(5, 4)
    corner, right, up, diagonal = (
        index[:-1, :-1].ravel(),
        index[1:, :-1].ravel(),
        index[:-1, 1:].ravel(),
        index[1:, 1:].ravel(),
    )
    edges = np.concatenate(
        [
            np.stack([index[:-1].ravel(), index[1:].ravel()], 1),
            np.stack([index[:, :-1].ravel(), index[:, 1:].ravel()], 1),
            np.stack([corner, diagonal], 1),
        ]
    )
    triangles = np.concatenate(
        [np.stack([corner, right, diagonal], 1), np.stack([corner, up, diagonal], 1)]
    )
    return nodes, edges, triangles


def _model() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Two tilted sheets of nodes, clusters 0 and 1, and one node in no cluster."""
    a_nodes, a_edges, a_tris = _sheet((0.0, 0.0, 40.0))
    b_nodes, b_edges, b_tris = _sheet((90.0, 30.0, 0.0))
    a_nodes[:, 2] += 0.4 * a_nodes[:, 1]
    b_nodes[:, 2] += 0.3 * b_nodes[:, 0] - 27.0
    nodes = np.concatenate([a_nodes, b_nodes, [[60.0, 100.0, 10.0]]])
    edges = np.concatenate([a_edges, b_edges + 20])
    triangles = np.concatenate([a_tris, b_tris + 20])
    cluster = np.concatenate([np.zeros(20, int), np.ones(20, int), [-1]])
    return nodes, edges, triangles, cluster


def _stripe() -> tuple[np.ndarray, np.ndarray]:
    image = np.full((480, 640), 12, np.uint8)
    v = np.arange(40, 440)
    u = 250.0 + 0.3 * v
    for du, level in ((-1, 140), (0, 255), (1, 140)):
        image[v, np.round(u).astype(int) + du] = level
    return image, np.stack([u, v], axis=1)


def _read(path: Path) -> np.ndarray:
    """The RGB picture at ``path``, checked to be a 1024 × 768 PNG with more than flat colour."""
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert bgr is not None and bgr.shape == (HEIGHT, WIDTH, 3)
    rgb = bgr[:, :, ::-1]
    packed = (rgb[:, :, 0].astype(np.int32) << 16) | (rgb[:, :, 1].astype(np.int32) << 8)
    assert len(np.unique(packed | rgb[:, :, 2])) > 20
    return rgb


def _pixels_of_hue(rgb: np.ndarray, colour: str) -> int:
    """How many saturated pixels have the hue of ``colour``: shading scales a colour, which
    keeps its hue, so this counts the colour however lit."""
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV).astype(int)
    swatch = np.uint8(np.round(np.array(to_rgb(colour)) * 255)).reshape(1, 1, 3)
    hue = int(cv2.cvtColor(swatch, cv2.COLOR_RGB2HSV)[0, 0, 0])
    near = np.minimum(np.abs(hsv[:, :, 0] - hue), 180 - np.abs(hsv[:, :, 0] - hue)) <= 3
    return int(np.count_nonzero(near & (hsv[:, :, 1] > 100) & (hsv[:, :, 2] > 40)))


# A legend swatch is about 280 px; a drawn cluster covers thousands.
DRAWN = 1500


def _all_five(folder: Path) -> dict[str, str]:
    """Draw each of the five pictures with matplotlib; the renderer each says it used."""
    image, centres = _stripe()
    nodes, edges, triangles, cluster = _model()
    return {
        "voxels": pictures.voxels_figure(
            folder / "voxels.png",
            np.concatenate([FLOOR[::2], *BLOCKS]),
            _centres(FLOOR),
            renderer="matplotlib",
        ),
        "obstacles": pictures.obstacles_figure(
            folder / "obstacles.png", OBSTACLES, CLUSTER, renderer="matplotlib"
        ),
        "model": pictures.model_figure(
            folder / "model.png", nodes, edges, triangles, cluster, renderer="matplotlib"
        ),
        "stripe": pictures.stripe_figure(folder / "stripe.png", image, centres, centres[::50] + 5),
        "error": pictures.error_figure(
            folder / "error.png",
            [50, 100, 150, 200, 250],
            {"to points": ([7.1, 5.0, 4.2, 4.0, 3.9], [1.0, 0.8, 0.6, 0.5, 0.5])},
        ),
    }


def test_each_picture_is_a_png_of_1024_by_768_with_something_in_it(
    tmp_path: Path, no_worker: None
) -> None:
    used = _all_five(tmp_path)
    assert set(used.values()) == {"matplotlib"}
    for name in used:
        _read(tmp_path / f"{name}.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(f"{n}.png" for n in used)


def test_clusters_are_drawn_in_their_colours(tmp_path: Path, no_worker: None) -> None:
    pictures.obstacles_figure(tmp_path / "o.png", OBSTACLES, CLUSTER, renderer="matplotlib")
    nodes, edges, triangles, cluster = _model()
    pictures.model_figure(
        tmp_path / "m.png", nodes, edges, triangles, cluster, renderer="matplotlib"
    )
    for name in ("o.png", "m.png"):
        rgb = _read(tmp_path / name)
        for index in (0, 1):
            assert _pixels_of_hue(rgb, pictures.cluster_colour(index)) > DRAWN, (name, index)
    # Obstacles coloured by cluster: cluster 2 too; nothing of a fourth colour.
    rgb = _read(tmp_path / "o.png")
    assert _pixels_of_hue(rgb, pictures.cluster_colour(2)) > DRAWN
    assert _pixels_of_hue(rgb, pictures.cluster_colour(4)) == 0


def test_a_faint_stripe_is_stretched_into_sight_and_rejections_by_reason(tmp_path: Path) -> None:
    """A stripe 14 DN over a 10 DN background is drawn white; each reason of the rejected
    lines has its own colour."""
    image = np.full((480, 640), 10, np.uint8)
    image[:, 300:303] = 24
    rejected = np.array([[301.0, v] for v in range(0, 480, 4)])
    reasons = ["ambiguous"] * 60 + ["too wide"] * 60
    pictures.stripe_figure(
        tmp_path / "s.png", image, np.zeros((0, 2)), rejected, reasons, frame="cam1, laser 2"
    )
    rgb = _read(tmp_path / "s.png")
    assert np.count_nonzero(rgb.min(axis=2) > 200) > 0.5 * 480 * 3  # the stripe, about 1:1
    assert _pixels_of_hue(rgb, pictures.cluster_colour(1)) > 100
    assert _pixels_of_hue(rgb, pictures.cluster_colour(2)) > 100
    with pytest.raises(ValueError, match="120 rejected_px but 3 rejected_reasons"):
        pictures.stripe_figure(tmp_path / "t.png", image, np.zeros((0, 2)), rejected, ["a"] * 3)


def test_the_replays_stripe_picture_names_its_frame_and_the_reasons(short_session) -> None:
    reader = SessionReader(short_session)
    rig = load_rig_calibration(reader.calibration_dir / "rig.yaml")
    example = example_stripe(reader, rig, ReplayConfig())
    assert example["frame"] == "cam0, laser 0, sweep 1"  # the middle of three sweeps
    frame = next(f for f in reader.sweeps()[1] if f.camera == "cam0" and f.laser == 0)
    np.testing.assert_array_equal(example["image_uint8"], reader.read_image(frame))
    assert len(example["centres_px"]) > 300
    assert len(example["rejected_px"]) == len(example["rejected_reasons"]) > 0
    assert set(example["rejected_reasons"]) <= set(REJECT_NAMES) - {"ok", "no peak"}


def test_cluster_colours_follow_a_fixed_cycle() -> None:
    assert pictures.cluster_colour(0) == pictures.cluster_colour(9)
    assert len({pictures.cluster_colour(i) for i in range(9)}) == 9
    assert pictures.cluster_colour(-1) not in {pictures.cluster_colour(i) for i in range(9)}


def test_the_same_input_makes_the_same_picture(tmp_path: Path, no_worker: None) -> None:
    # Integer voxel indices and float voxel centres describe the same voxels.
    measured = np.concatenate([FLOOR[1::2], *BLOCKS])
    pictures.voxels_figure(tmp_path / "a.png", measured, _centres(FLOOR), renderer="matplotlib")
    pictures.voxels_figure(
        tmp_path / "b.png", _centres(measured), _centres(FLOOR), renderer="matplotlib"
    )
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()


def test_the_cad_may_be_a_mesh(tmp_path: Path, no_worker: None) -> None:
    vertices = np.array([[0, 0, 0], [200, 0, 0], [200, 150, 0], [0, 150, 0]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    used = pictures.voxels_figure(
        tmp_path / "v.png", _centres(BLOCKS[0]), (vertices, faces), renderer="matplotlib"
    )
    assert used == "matplotlib"
    rgb = _read(tmp_path / "v.png")
    assert _pixels_of_hue(rgb, pictures.cluster_colour(0)) > DRAWN  # the measured blue


def test_open3d_renders_here_or_says_why(tmp_path: Path) -> None:
    try:
        used = pictures.obstacles_figure(tmp_path / "o.png", OBSTACLES, CLUSTER, renderer="open3d")
    except renderers.RenderError as err:
        assert renderers.open3d_unavailable_reason() == str(err)
        assert not (tmp_path / "o.png").exists()
        pytest.skip(f"Open3D cannot render on this machine: {err}")
    assert used == "open3d"
    rgb = _read(tmp_path / "o.png")
    for index in (0, 1, 2):
        assert _pixels_of_hue(rgb, pictures.cluster_colour(index)) > DRAWN


def _run_worker_on(scene: dict[str, np.ndarray], folder: Path) -> np.ndarray:
    """The worker's picture of ``scene``, skipping the test where Open3D cannot render."""
    np.savez(folder / "scene.npz", **scene)
    done = subprocess.run(
        [sys.executable, "-c", _RENDER_SCENE_FILE],
        cwd=folder,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    if done.returncode < 0 or "could open no hidden window" in done.stderr:
        pytest.skip(f"Open3D cannot render on this machine: {done.stderr[-300:]}")
    assert done.returncode == 0, done.stderr
    return np.load(folder / "image.npy")


# The worker's rendering alone, in a process of its own as the worker runs it.
_RENDER_SCENE_FILE = """
import numpy as np
from stripescan.report.render_worker import render
with np.load("scene.npz") as data:
    np.save("image.npy", render(dict(data)))
"""


def test_the_worker_draws_the_view_asked_for_exactly_and_always_alike(tmp_path: Path) -> None:
    # Seen from +z with +y up, 1 px a mm, the picture 80 × 60 px centred on the origin: a
    # 20 × 10 mm quad, a 60 mm segment 2 px wide and a 4 px dot, each in a colour of its own.
    red, green, blue = (0.8, 0.2, 0.1), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
    scene = {
        render_worker.QUADS_MM: np.array([[[0, 0, 0], [20, 0, 0], [20, 10, 0], [0, 10, 0]]], float),
        render_worker.QUAD_RGB: np.array([red]),
        render_worker.TRIANGLES_MM: np.zeros((0, 3, 3)),
        render_worker.TRIANGLE_RGB: np.zeros((0, 3)),
        render_worker.SEGMENTS_MM: np.array([[[-30, -20, 0], [30, -20, 0]]], float),
        render_worker.SEGMENT_RGB: np.array([green]),
        render_worker.POINTS_MM: np.array([[-20.0, 20.0, 0.0]]),
        render_worker.POINT_RGB: np.array([blue]),
        render_worker.CENTRE_MM: np.zeros(3),
        render_worker.VIEW_DIR: np.array([0.0, 0.0, 1.0]),
        render_worker.UP: np.array([0.0, 1.0, 0.0]),
        render_worker.HALF_SIZE_MM: np.array([40.0, 30.0]),
        render_worker.DEPTH_MM: np.array(50.0),
        render_worker.SIZE_PX: np.array([80, 60]),
        render_worker.LINE_WIDTH_PX: np.array(2.0),
        render_worker.POINT_SIZE_PX: np.array(4.0),
    }
    first = tmp_path / "first"
    first.mkdir()
    image = _run_worker_on(scene, first)
    assert image.dtype == np.uint8 and image.shape == (60, 80, 3)

    def where(rgb: tuple[float, float, float]) -> tuple[int, int, int, int]:
        """Columns and rows (first, last) of the pixels of exactly colour ``rgb``."""
        rows, columns = np.nonzero(np.all(image == np.rint(np.array(rgb) * 255), axis=2))
        return int(columns.min()), int(columns.max()), int(rows.min()), int(rows.max())

    # Row 0 is the top; x goes right and y up from the centre at pixel (40, 30).
    assert where(red) == (40, 59, 20, 29)
    assert where(green) == (10, 69, 49, 50)
    assert where(blue) == (18, 21, 8, 11)
    drawn = 20 * 10 + 60 * 2 + 4 * 4
    assert np.count_nonzero(np.all(image == 255, axis=2)) == 80 * 60 - drawn
    second = tmp_path / "second"
    second.mkdir()
    assert np.array_equal(_run_worker_on(scene, second), image)


def test_the_environment_forces_matplotlib(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, no_worker: None
) -> None:
    monkeypatch.setenv(renderers.RENDERER_ENV, "matplotlib")
    assert pictures.obstacles_figure(tmp_path / "o.png", OBSTACLES) == "matplotlib"
    _read(tmp_path / "o.png")


def test_an_argument_beats_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(renderers.RENDERER_ENV, "matplotlib")
    monkeypatch.setenv(render_worker.FAULT_ENV, "exit")
    with pytest.raises(renderers.RenderError, match="status 1"):
        pictures.obstacles_figure(tmp_path / "o.png", OBSTACLES, renderer="open3d")


def test_unknown_renderers_are_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValueError, match="renderer"):
        pictures.obstacles_figure(tmp_path / "o.png", OBSTACLES, renderer="vtk")  # type: ignore[arg-type]
    monkeypatch.setenv(renderers.RENDERER_ENV, "vtk")
    with pytest.raises(ValueError, match=renderers.RENDERER_ENV):
        pictures.obstacles_figure(tmp_path / "o.png", OBSTACLES)
    assert not (tmp_path / "o.png").exists()


@pytest.mark.parametrize(
    ("fault", "said"), [("exit", "exited with status 1"), ("abort", "killed by SIGABRT")]
)
def test_a_failing_worker_falls_back_to_matplotlib(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fault: str, said: str
) -> None:
    monkeypatch.setenv(render_worker.FAULT_ENV, fault)
    assert pictures.obstacles_figure(tmp_path / "o.png", OBSTACLES, CLUSTER) == "matplotlib"
    assert said in (renderers.open3d_unavailable_reason() or "")
    rgb = _read(tmp_path / "o.png")
    assert _pixels_of_hue(rgb, pictures.cluster_colour(1)) > DRAWN


def _count_worker_runs(monkeypatch: pytest.MonkeyPatch) -> list[subprocess.Popen]:
    """A list that gets every process started from now on (the workers)."""
    runs: list[subprocess.Popen] = []

    class Counted(subprocess.Popen):
        def __init__(self, *args: object, **kwargs: object) -> None:
            super().__init__(*args, **kwargs)  # type: ignore[arg-type]
            runs.append(self)

    monkeypatch.setattr(subprocess, "Popen", Counted)
    return runs


def test_a_hanging_worker_is_killed_and_open3d_given_up(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(render_worker.FAULT_ENV, "hang")
    monkeypatch.setattr(renderers, "WORKER_TIMEOUT_S", 0.5)
    runs = _count_worker_runs(monkeypatch)
    nodes, edges, triangles, cluster = _model()
    assert pictures.obstacles_figure(tmp_path / "o.png", OBSTACLES) == "matplotlib"
    assert "timed out" in (renderers.open3d_unavailable_reason() or "")
    # A timeout counts as a failure like any other: the next picture starts no worker, so a
    # report loses the timeout once.
    assert pictures.model_figure(tmp_path / "m.png", nodes, edges, triangles, cluster) == (
        "matplotlib"
    )
    assert len(runs) == 1
    _read(tmp_path / "o.png")


def test_after_one_failure_auto_stops_trying_open3d(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(render_worker.FAULT_ENV, "exit")
    runs = _count_worker_runs(monkeypatch)
    nodes, edges, triangles, cluster = _model()
    assert pictures.obstacles_figure(tmp_path / "o.png", OBSTACLES) == "matplotlib"
    assert pictures.model_figure(tmp_path / "m.png", nodes, edges, triangles, cluster) == (
        "matplotlib"
    )
    assert len(runs) == 1
    # Asked for by name, Open3D is tried again (and fails again).
    with pytest.raises(renderers.RenderError):
        pictures.obstacles_figure(tmp_path / "again.png", OBSTACLES, renderer="open3d")
    assert len(runs) == 2


def test_a_reports_pictures_share_one_worker_started_at_once_and_stopped_after(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    runs = _count_worker_runs(monkeypatch)
    nodes, edges, triangles, cluster = _model()
    with renderers.one_worker("auto"):
        assert len(runs) == 1  # started before the first picture is asked for
        used = {
            pictures.obstacles_figure(tmp_path / "o.png", OBSTACLES),
            pictures.model_figure(tmp_path / "m.png", nodes, edges, triangles, cluster),
            pictures.voxels_figure(tmp_path / "v.png", FLOOR, _centres(BLOCKS[0])),
        }
        errors = {"paper's measure": ([5.0, 4.0], [0.5, 0.4])}
        chart = renderers.chart_later(
            tmp_path / "e.png", "error_figure", node_counts=[50, 100], errors_mm=errors
        )
        assert chart.result() == "matplotlib"  # drawn by the worker too
    if renderers.open3d_unavailable_reason() is not None:
        pytest.skip(f"Open3D cannot render here: {renderers.open3d_unavailable_reason()}")
    assert used == {"open3d"} and len(runs) == 1
    assert runs[0].poll() == 0  # ended at the end of its input, not killed
    with renderers.one_worker("matplotlib"):
        assert len(runs) == 1  # no worker for pictures that will not try Open3D
    for name in ("o", "m", "v", "e"):
        _read(tmp_path / f"{name}.png")


def test_a_worker_that_fails_inside_the_block_is_not_asked_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(render_worker.FAULT_ENV, "abort")
    runs = _count_worker_runs(monkeypatch)
    with renderers.one_worker("auto"):
        assert pictures.obstacles_figure(tmp_path / "o.png", OBSTACLES) == "matplotlib"
        assert pictures.obstacles_figure(tmp_path / "p.png", OBSTACLES) == "matplotlib"
        with pytest.raises(renderers.RenderError, match="SIGABRT"):
            pictures.obstacles_figure(tmp_path / "q.png", OBSTACLES, renderer="open3d")
    assert len(runs) == 2 and all(run.poll() is not None for run in runs)


def test_a_failure_leaves_nothing_under_the_final_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(render_worker.FAULT_ENV, "abort")
    with pytest.raises(renderers.RenderError):
        pictures.obstacles_figure(tmp_path / "o.png", OBSTACLES, renderer="open3d")
    assert list(tmp_path.iterdir()) == []


def test_a_crash_while_writing_keeps_the_old_picture_and_no_half_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, no_worker: None
) -> None:
    target = tmp_path / "o.png"
    pictures.obstacles_figure(target, OBSTACLES, renderer="matplotlib")
    before = target.read_bytes()

    def half_then_crash(self: Figure, file: object, **kwargs: object) -> None:
        file.write(before[: len(before) // 2])  # type: ignore[attr-defined]
        raise OSError("disk full")

    monkeypatch.setattr(Figure, "savefig", half_then_crash)
    with pytest.raises(OSError, match="disk full"):
        pictures.obstacles_figure(target, OBSTACLES, CLUSTER, renderer="matplotlib")
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["o.png"]


def test_bad_input_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    nodes, edges, triangles, cluster = _model()
    with pytest.raises(ValueError, match="obstacle_centres_mm"):
        pictures.obstacles_figure(tmp_path / "a.png", np.zeros((4, 2)))
    with pytest.raises(ValueError, match="cluster"):
        pictures.obstacles_figure(tmp_path / "b.png", OBSTACLES, CLUSTER[:-1])
    with pytest.raises(ValueError, match="triangles"):
        pictures.model_figure(tmp_path / "c.png", nodes, edges, triangles + len(nodes), cluster)
    with pytest.raises(ValueError, match="image_uint8"):
        pictures.stripe_figure(tmp_path / "d.png", np.zeros((4, 4)), np.zeros((0, 2)))
    with pytest.raises(ValueError, match="errors_mm"):
        pictures.error_figure(tmp_path / "e.png", [50, 100], {"x": ([1.0], [0.1])})
    assert list(tmp_path.iterdir()) == []


def test_an_empty_scan_still_makes_every_picture(tmp_path: Path, no_worker: None) -> None:
    none3, no_edges = np.zeros((0, 3)), np.zeros((0, 2), int)
    # Empty 3D scenes are drawn at once, whatever renderer is asked for: there is nothing to
    # render, only to say so.
    used = {
        "obstacles": pictures.obstacles_figure(tmp_path / "obstacles.png", none3),
        "clusters": pictures.obstacles_figure(tmp_path / "clusters.png", none3, np.zeros(0, int)),
        "voxels": pictures.voxels_figure(tmp_path / "voxels.png", np.zeros((0, 3), int), none3),
        "model": pictures.model_figure(tmp_path / "model.png", none3, no_edges, [], []),
    }
    assert set(used.values()) == {"matplotlib"}
    pictures.stripe_figure(tmp_path / "stripe.png", _stripe()[0], np.zeros((0, 2)))
    pictures.error_figure(tmp_path / "error.png", [], {})
    # Nodes and edges but no patches: drawn (here by matplotlib), with a note.
    nodes, edges, _, cluster = _model()
    pictures.model_figure(
        tmp_path / "patchless.png", nodes, edges, [], cluster, renderer="matplotlib"
    )
    for name in (*used, "stripe", "error", "patchless"):
        _read(tmp_path / f"{name}.png")


def test_the_worker_refuses_a_wrong_command_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert render_worker.main(["scene.npz", "image.npy"]) == 2
    assert "usage" in capsys.readouterr().err
