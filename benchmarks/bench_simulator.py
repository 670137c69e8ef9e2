"""Simulator speed on the bundled Fig. 10 scene at 640x480, and the PNG coding of its frames.

A sweep renders four frames per camera (ambient, three lasers) from one primary ray cast; the
baseline casts the camera's rays again for every frame. PNG coding compares the session
writer's Huffman-only deflate with zlib's default strategy at level 9, on the same frames.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from benchmarks.figures import Figure
from stripescan.config.scene import load_scene
from stripescan.simulator.imaging import read_imaging
from stripescan.simulator.record import frame_rng
from stripescan.simulator.render import Renderer
from stripescan.simulator.scan_path import scan_path
from stripescan.simulator.simulated_rig import read_sim_rig
from tests.conftest import SCENES

SCENE = SCENES / "fig10.yaml"
SWEEPS = 6


def _frames(renderer: Renderer, imaging, T: np.ndarray, sweep: int, recast: bool) -> list:
    images = []
    hits = renderer.cast_camera(T, 0)
    ambient = renderer.radiance(hits, 0, None)
    for slot, laser in enumerate([None, *renderer.lasers_in_world(T)]):
        if recast and slot:
            hits = renderer.cast_camera(T, 0)
            ambient = renderer.radiance(hits, 0, None)
        light = None if laser is None else renderer.radiance(hits, 0, [laser])
        images.append(imaging.expose(ambient, light, frame_rng(0, sweep, 0, slot)))
    return images


def run() -> list[Figure]:
    scene = load_scene(SCENE)
    rig = read_sim_rig(scene.source, scene.rig)
    imaging = read_imaging(scene.source, scene.imaging)
    poses = scan_path(scene.source, scene.path, rig.T_flange_sensor)[:SWEEPS]
    renderer = Renderer(scene, rig, imaging)
    _frames(renderer, imaging, poses[0], 0, False)  # warm-up: Open3D builds its BVH lazily

    seconds = {}
    images = []
    for recast in (False, True):
        started = time.perf_counter()
        for sweep, T in enumerate(poses):
            images += _frames(renderer, imaging, T, sweep, recast)
        seconds[recast] = (time.perf_counter() - started) / (4 * len(poses))

    huffman = [
        cv2.IMWRITE_PNG_COMPRESSION,
        9,
        cv2.IMWRITE_PNG_STRATEGY,
        cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
    ]
    default = [cv2.IMWRITE_PNG_COMPRESSION, 9]
    coded = {}
    for name, params in (("huffman", huffman), ("default", default)):
        started = time.perf_counter()
        sizes = [len(cv2.imencode(".png", image, params)[1]) for image in images[:8]]
        coded[name] = ((time.perf_counter() - started) / 8, float(np.mean(sizes)))
    return [
        Figure("simulator_frame_640x480", 1000 * seconds[False], "ms/frame", 1000 * seconds[True]),
        Figure(
            "png_encode_640x480", 1000 * coded["huffman"][0], "ms/frame", 1000 * coded["default"][0]
        ),
        Figure(
            "png_size_640x480", coded["huffman"][1] / 1000, "kB/frame", coded["default"][1] / 1000
        ),
    ]


if __name__ == "__main__":
    for figure in run():
        print(figure.line())
