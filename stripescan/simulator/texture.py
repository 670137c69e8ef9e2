"""The printed face of a calibration target as an albedo map over the board plane (mm)."""

from __future__ import annotations

import cv2
import numpy as np

from stripescan.config.scene import Target

BLACK_ALBEDO = 0.05
WHITE_ALBEDO = 0.9
TEXELS_PER_MM = 4.0


class TargetTexture:
    """Albedo of the target's printed face at board coordinates (x, y) in mm, origin at the
    board centre, x along its columns and y along its rows (OpenCV's board convention)."""

    def __init__(self, target: Target):
        self.target = target
        width_mm, height_mm = target.extent_mm
        size = (int(round(width_mm * TEXELS_PER_MM)), int(round(height_mm * TEXELS_PER_MM)))
        self._origin_mm = np.array([-width_mm / 2, -height_mm / 2])
        self._image = self._print(size).astype(np.float32) / 255.0
        self._image = BLACK_ALBEDO + (WHITE_ALBEDO - BLACK_ALBEDO) * self._image

    def _print(self, size: tuple[int, int]) -> np.ndarray:
        """The 8-bit print of the board (white 255, black 0), size (width, height) in texels."""
        t = self.target
        nx, ny = t.squares
        margin = int(round(t.margin_mm * TEXELS_PER_MM))
        if t.kind == "charuco":
            dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, t.dictionary))
            board = cv2.aruco.CharucoBoard((nx, ny), t.square_mm, t.marker_mm, dictionary)
            return board.generateImage(size, marginSize=margin, borderBits=1)
        image = np.full((size[1], size[0]), 255, np.uint8)
        square = t.square_mm * TEXELS_PER_MM
        rows, cols = np.mgrid[0 : size[1], 0 : size[0]]
        i = np.floor((cols + 0.5 - margin) / square)
        j = np.floor((rows + 0.5 - margin) / square)
        on_board = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        image[on_board & ((i + j) % 2 == 0)] = 0
        return image

    def albedo(self, xy_mm: np.ndarray) -> np.ndarray:
        """Albedo (N,) at board points (N, 2) mm, bilinear between texels; white off the print."""
        texel = (xy_mm - self._origin_mm) * TEXELS_PER_MM - 0.5
        # cv2.remap takes maps narrower than 32767: lay the points out in rows of 4096.
        n = len(texel)
        padded = np.zeros((-(-n // 4096) * 4096, 2), np.float32)
        padded[:n] = texel
        maps = padded.reshape(-1, 4096, 2)
        return (
            cv2.remap(
                self._image,
                maps[..., 0],
                maps[..., 1],
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=WHITE_ALBEDO,
            )
            .ravel()[:n]
            .astype(np.float64)
        )
