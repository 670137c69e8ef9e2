"""The stripes of a rig's frames: each laser frame read the way its rig says, with the laser's
intensity and, in its camera, the laser's image region (``calibration.laser_imaging``)."""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import replace

import numpy as np

from stripescan.calibration.rig_calibration import RigCalibration
from stripescan.triangulation.stripes import Stripe, StripeSettings, extract_stripe


class RigStripes:
    """Stripe extraction for one rig's frames with ``settings``; each region's mask is drawn
    once per camera, laser and image size."""

    def __init__(self, rig: RigCalibration, settings: StripeSettings) -> None:
        self.rig, self.settings = rig, settings
        self._lasers = {laser.id: laser for laser in rig.lasers}
        self._masks: dict[tuple[str, int, tuple[int, int]], np.ndarray] = {}
        self._only: dict[tuple[int, ...], RigStripes] = {}

    def only(self, lasers: Collection[int]) -> RigStripes:
        """The extraction for the rig with just ``lasers`` (ids of its lasers): what a frame
        lit by those lasers together may hold. Made once per set of lasers."""
        key = tuple(sorted(lasers))
        if key not in self._only:
            kept = tuple(laser for laser in self.rig.lasers if laser.id in key)
            self._only[key] = RigStripes(replace(self.rig, lasers=kept), self.settings)
        return self._only[key]

    def region(self, camera: str, laser: int, shape: tuple[int, int]) -> np.ndarray | None:
        """(H, W) bool: where ``laser``'s stripe may be in ``camera``'s image of ``shape``, or
        None where the rig gives no region (the whole image)."""
        region = self._lasers[laser].regions.get(camera)
        if region is None:
            return None
        key = (camera, laser, shape)
        if key not in self._masks:
            self._masks[key] = region.mask(*shape)
        return self._masks[key]

    def intensity(self, image: np.ndarray, laser: int) -> np.ndarray:
        """The grey level (H, W uint8) ``laser``'s stripe is read from in a frame."""
        return self._lasers[laser].intensity.of(image)[0]

    def extract(
        self, image: np.ndarray, ambient: np.ndarray | None, camera: str, laser: int
    ) -> Stripe:
        """The stripe of ``laser`` in ``camera``'s frame ``image`` (grey or B, G, R) against
        its ambient frame (None: none)."""
        return extract_stripe(
            image,
            ambient,
            orientation=self.rig.stripe_orientation,
            settings=self.settings,
            region=self.region(camera, laser, image.shape[:2]),
            intensity=self._lasers[laser].intensity,
        )
