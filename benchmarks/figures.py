"""One measured figure of a benchmark, with the baseline measured beside it if there is one."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Figure:
    name: str
    value: float
    unit: str
    baseline: float | None = None

    @property
    def ratio(self) -> float | None:
        """How many times better than the baseline: baseline / value for times."""
        if self.baseline is None or self.value == 0:
            return None
        return self.baseline / self.value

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
