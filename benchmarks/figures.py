"""One measured figure of a benchmark, with the baseline measured beside it if there is one."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Figure:
    """``name: value unit``, and a ``baseline`` measured in the same run where there is one;
    lower is better (times, errors) unless ``higher_is_better`` (rates, counts)."""

    name: str
    value: float
    unit: str
    baseline: float | None = None
    higher_is_better: bool = False

    @property
    def ratio(self) -> float | None:
        """How many times better than the baseline: baseline / value, or value / baseline
        where higher is better."""
        if self.baseline is None:
            return None
        top, bottom = (
            (self.value, self.baseline) if self.higher_is_better else (self.baseline, self.value)
        )
        return None if bottom == 0 else top / bottom

    def line(self) -> str:
        text = f"{self.name}: {self.value:.4g} {self.unit}"
        if self.baseline is not None:
            text += f" (baseline: {self.baseline:.4g} {self.unit}, ratio {self.ratio:.2f}x)"
        return text

    def as_dict(self) -> dict:
        return {
            "value": self.value,
            "unit": self.unit,
            "baseline": self.baseline,
            "ratio": self.ratio,
        }
