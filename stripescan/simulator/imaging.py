"""The simulated image sensor: laser speckle, blooming, a reflection in the cover glass, colour,
optics blur, shot and read noise, quantisation and saturation."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from stripescan.calibration.laser_imaging import Intensity
from stripescan.utils.validation import FieldError, is_int
from stripescan.utils.yaml_fields import FieldReader


@dataclass(frozen=True)
class Imaging:
    """How light becomes 8-bit grey levels (DN), and how the scene is lit besides the lasers.

    ``ambient_dn`` is the grey level of a white Lambertian surface under the ambient light alone
    when it faces ``ambient_direction`` (world frame, the way the light travels);
    ``ambient_diffuse`` is the share of that light that comes from all directions. Radiance is
    in DN before noise; ``full_well_e`` electrons make 255 DN, which sets the shot noise; past
    that the pixel saturates (a stripe brighter than 255 DN has a clipped core).
    ``supersample`` odd n casts n×n rays per pixel and averages them (antialiasing).
    ``ambient_direction`` is stored as a unit vector.

    What a real laser stripe adds to the ideal one, all off by default:
    ``speckle_contrast`` (0..1) multiplies the laser light by a speckle pattern of that
    contrast (the standard deviation over the mean; 1 is fully developed speckle) with grains
    about ``speckle_grain_px`` across, new in every frame; ``bloom_fraction`` of the laser light
    is scattered into a halo round it, a Gaussian of ``bloom_sigma_px``; ``reflection_fraction``
    of it comes back from the cover glass as a fainter copy shifted by ``reflection_offset_px``
    (u, v). ``laser_rgb`` (R, G, B), when given, makes the sensor a colour one (frames B, G, R):
    the laser's light in each channel, against white ambient light.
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
    speckle_contrast: float = 0.0
    speckle_grain_px: float = 1.5
    bloom_fraction: float = 0.0
    bloom_sigma_px: float = 10.0
    reflection_fraction: float = 0.0
    reflection_offset_px: tuple[float, float] = (0.0, 0.0)
    laser_rgb: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("exposure_us", "full_well_e", "speckle_grain_px", "bloom_sigma_px"):
            if not getattr(self, name) > 0:
                raise FieldError(name, "a positive number", getattr(self, name))
        for name in ("ambient_dn", "blur_sigma_px", "read_noise_dn", "black_level_dn"):
            if not getattr(self, name) >= 0:
                raise FieldError(name, "a number >= 0", getattr(self, name))
        for name in ("ambient_diffuse", "speckle_contrast", "bloom_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise FieldError(name, "a share in [0, 1]", getattr(self, name))
        if not 0.0 <= self.reflection_fraction < 1.0:
            raise FieldError("reflection_fraction", "a share in [0, 1)", self.reflection_fraction)
        if not is_int(self.supersample) or self.supersample < 1 or self.supersample % 2 == 0:
            raise FieldError("supersample", "an odd whole number of at least 1", self.supersample)
        direction = np.asarray(self.ambient_direction, dtype=np.float64)
        if direction.shape != (3,) or not np.linalg.norm(direction) > 0:
            raise FieldError("ambient_direction", "a non-zero vector", list(direction))
        unit = tuple(float(v) for v in direction / np.linalg.norm(direction))
        object.__setattr__(self, "ambient_direction", unit)
        offset = tuple(float(v) for v in np.asarray(self.reflection_offset_px, np.float64))
        if len(offset) != 2 or not all(np.isfinite(offset)):
            raise FieldError("reflection_offset_px", "2 finite numbers (u, v px)", offset)
        object.__setattr__(self, "reflection_offset_px", offset)
        if self.laser_rgb is not None:
            rgb = tuple(float(v) for v in np.asarray(self.laser_rgb, np.float64))
            if len(rgb) != 3 or not all(0.0 <= v <= 1.0 for v in rgb) or max(rgb) == 0:
                raise FieldError("laser_rgb", "3 shares in [0, 1] (R, G, B), one above 0", rgb)
            object.__setattr__(self, "laser_rgb", rgb)

    def laser_intensity(self) -> Intensity | None:
        """How a colour frame gives the stripe: the channel the laser lights most (None for a
        grey sensor)."""
        if self.laser_rgb is None:
            return None
        red, green, blue = self.laser_rgb
        strongest = int(np.argmax([blue, green, red]))  # B, G, R, as the frames hold them
        return Intensity(tuple(float(k == strongest) for k in range(3)))

    def expose(
        self, ambient_dn: np.ndarray, laser_dn: np.ndarray | None, rng: np.random.Generator
    ) -> np.ndarray:
        """An 8-bit image from noiseless radiance (H, W, DN) in the ambient light and, for a
        laser frame, in the laser's light; (H, W) grey, or (H, W, 3) B, G, R for a colour
        sensor. ``rng`` gives the speckle and the noise."""
        light = None if laser_dn is None else self._laser_light(laser_dn, rng)
        if self.laser_rgb is None:
            image = ambient_dn if light is None else ambient_dn + light
            return self._record(image.astype(np.float32), rng)
        channels = [
            ambient_dn if light is None else ambient_dn + share * light
            for share in self.laser_rgb[::-1]  # B, G, R
        ]
        return self._record(np.dstack(channels).astype(np.float32), rng)

    def _laser_light(self, laser_dn: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The laser's light as the optics deliver it: speckled, bloomed, reflected."""
        light = laser_dn.astype(np.float64)
        if self.speckle_contrast > 0:
            light = light * self._speckle(light.shape, rng)
        if self.bloom_fraction > 0:
            halo = cv2.GaussianBlur(light, (0, 0), self.bloom_sigma_px)
            light = (1.0 - self.bloom_fraction) * light + self.bloom_fraction * halo
        if self.reflection_fraction > 0:
            du, dv = self.reflection_offset_px
            shift = np.float64([[1, 0, du], [0, 1, dv]])
            ghost = cv2.warpAffine(light, shift, light.shape[::-1], flags=cv2.INTER_LINEAR)
            light = light + self.reflection_fraction * ghost
        return light

    def _speckle(self, shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
        """A speckle pattern of mean 1 and contrast ``speckle_contrast``: the intensity of a
        smoothed complex Gaussian field (fully developed speckle, exponentially distributed),
        blended with 1."""
        field = rng.standard_normal((*shape, 2))
        field = cv2.GaussianBlur(field, (0, 0), self.speckle_grain_px / 2.0)
        intensity = np.sum(field**2, axis=2)
        pattern = intensity / intensity.mean()
        return 1.0 + self.speckle_contrast * (pattern - 1.0)

    def _record(self, radiance_dn: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Optics blur, shot and read noise, rounding and clipping of radiance (DN)."""
        image = radiance_dn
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
    vectors = {"ambient_direction": 3, "reflection_offset_px": 2, "laser_rgb": 3}
    values = {
        name: f.integer(name) if name == "supersample" else f.number(name)
        for name in Imaging.__dataclass_fields__
        if name not in vectors and f.has(name)
    }
    for name, size in vectors.items():
        if f.has(name):
            values[name] = tuple(f.numbers(name, (size,)))
    return f.build(None, Imaging, **values)
