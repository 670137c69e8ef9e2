"""The simulated image sensor: optics blur, shot and read noise, quantisation and saturation."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from stripescan.utils.validation import FieldError, is_int
from stripescan.utils.yaml_fields import FieldReader


@dataclass(frozen=True)
class Imaging:
    """How light becomes 8-bit grey levels (DN), and how the scene is lit besides the lasers.

    ``ambient_dn`` is the grey level of a white Lambertian surface under the ambient light alone
    when it faces ``ambient_direction`` (world frame, the way the light travels);
    ``ambient_diffuse`` is the share of that light that comes from all directions. Radiance is
    in DN before noise; ``full_well_e`` electrons make 255 DN, which sets the shot noise; past
    that the pixel saturates.
    ``supersample`` odd n casts n×n rays per pixel and averages them (antialiasing).
    ``ambient_direction`` is stored as a unit vector.
    """

    exposure_us: float = 4000.0
    ambient_dn: float = 24.0
    ambient_direction: tuple[float, float, float] = (0.3, 0.2, -1.0)
    ambient_diffuse: float = 0.4
    blur_sigma_px: float = 0.6
    full_well_e: float = 10000.0
    read_noise_dn: float = 0.4
    black_level_dn: float = 0.0
    supersample: int = 1

    def __post_init__(self) -> None:
        for name in ("exposure_us", "full_well_e"):
            if not getattr(self, name) > 0:
                raise FieldError(name, "a positive number", getattr(self, name))
        for name in ("ambient_dn", "blur_sigma_px", "read_noise_dn", "black_level_dn"):
            if not getattr(self, name) >= 0:
                raise FieldError(name, "a number >= 0", getattr(self, name))
        if not 0.0 <= self.ambient_diffuse <= 1.0:
            raise FieldError("ambient_diffuse", "a share in [0, 1]", self.ambient_diffuse)
        if not is_int(self.supersample) or self.supersample < 1 or self.supersample % 2 == 0:
            raise FieldError("supersample", "an odd whole number of at least 1", self.supersample)
        direction = np.asarray(self.ambient_direction, dtype=np.float64)
        if direction.shape != (3,) or not np.linalg.norm(direction) > 0:
            raise FieldError("ambient_direction", "a non-zero vector", list(direction))
        unit = tuple(float(v) for v in direction / np.linalg.norm(direction))
        object.__setattr__(self, "ambient_direction", unit)

    def expose(self, radiance_dn: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """An 8-bit image (H, W) from noiseless radiance (H, W, DN), using ``rng`` for noise."""
        image = radiance_dn.astype(np.float32)
        if self.blur_sigma_px > 0:
            image = cv2.GaussianBlur(
                image, (0, 0), self.blur_sigma_px, borderType=cv2.BORDER_REPLICATE
            )
        e_per_dn = self.full_well_e / 255.0
        signal = np.clip(image, 0.0, 255.0 * 1.5)  # the well fills a little past 255 DN
        # Shot noise as a Gaussian of the Poisson's variance (electron counts here are in the
        # tens and more, where the two agree), together with the read noise in one draw.
        sigma = np.sqrt(signal / e_per_dn + self.read_noise_dn**2)
        dn = signal + self.black_level_dn + sigma * rng.standard_normal(image.shape, np.float32)
        return np.clip(np.rint(dn), 0, 255).astype(np.uint8)


def read_imaging(path: Path, data: Mapping[str, Any]) -> Imaging:
    """The imaging parameters of a scene's ``imaging`` mapping; defaults fill what is absent."""
    f = FieldReader(path, data, "imaging", allowed=tuple(Imaging.__dataclass_fields__))
    values = {
        name: f.integer(name) if name == "supersample" else f.number(name)
        for name in Imaging.__dataclass_fields__
        if name != "ambient_direction" and f.has(name)
    }
    if f.has("ambient_direction"):
        values["ambient_direction"] = tuple(f.numbers("ambient_direction", (3,)))
    return f.build(None, Imaging, **values)
