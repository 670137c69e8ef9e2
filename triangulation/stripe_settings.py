"""How stripe centres are found and when a scan line is rejected: the settings of
:func:`stripescan.triangulation.stripes.extract_stripe`, apart from it so that what reads them
(a command line, a configuration file) needs none of the compiled kernels."""

from __future__ import annotations

from dataclasses import dataclass

METHODS = ("com", "gaussian", "steger")


@dataclass(frozen=True)
class StripeSettings:
    """How stripe centres are found and when a line is rejected (px, DN)."""

    method: str = "gaussian"
    window_px: int = 7  # the least half-width of the com window (px); a wider stripe widens it
    max_width_px: float = 96.0  # a stripe wider than this at half maximum is no stripe (px)
    line_smoothing: int = 2  # lines either side whose profiles com and gaussian average
    # The Gaussian fit's samples lie within this many widths (FWHM) of the middle: the core,
    # where a profile is most Gaussian; oblique surfaces and blooming skew its tails.
    gaussian_reach: float = 0.6
    threshold_sigma: float = 6.0  # a peak must exceed this many noise sigmas of the difference
    min_peak_dn: float = 8.0  # and this absolute level (DN)
    # or these lower ones, on a line joined through its neighbours to one above the first
    weak_threshold_sigma: float = 4.0
    weak_min_peak_dn: float = 4.0
    link_px: float = 3.0  # farthest apart the centres of neighbouring lines of one stripe lie
    end_falloff: float = 0.7  # a stripe's end line below this × its neighbour's peak is dropped
    ambiguity_ratio: float = 0.5  # a second peak at >= ratio * the stripe's peak rejects...
    dip_ratio: float = 0.5  # ...when the profile dips to <= ratio * its height between them
    steger_sigma_px: float = 1.5  # least Gaussian smoothing for Steger's derivatives (px)
    steger_max_offset_px: float = 1.5  # least reach of a Steger centre from its pixel (px)
    saturation_dn: int = 255  # a raw laser-frame value at or above this is clipped (DN)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, not {self.method!r}")
        if self.window_px < 1:
            raise ValueError(f"window_px must be at least 1, not {self.window_px}")
        if not self.max_width_px >= 2.0:
            raise ValueError(f"max_width_px must be at least 2, not {self.max_width_px}")
        if not self.gaussian_reach > 0:
            raise ValueError(f"gaussian_reach must be positive, not {self.gaussian_reach}")
        if self.line_smoothing < 0:
            raise ValueError(f"line_smoothing must be 0 or more, not {self.line_smoothing}")
        if not (
            self.weak_threshold_sigma <= self.threshold_sigma
            and self.weak_min_peak_dn <= self.min_peak_dn
        ):
            raise ValueError("the weak thresholds must not exceed threshold_sigma and min_peak_dn")
        if not 0.0 < self.dip_ratio <= 1.0:
            raise ValueError(f"dip_ratio must be in (0, 1], not {self.dip_ratio}")
        if not self.steger_sigma_px > 0:
            raise ValueError(f"steger_sigma_px must be positive, not {self.steger_sigma_px}")
