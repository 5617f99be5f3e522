"""The One Euro filter (Casiez, Roussel and Vogel, "1 euro filter: a simple speed-based low-pass filter for noisy
input in interactive systems", CHI 2012): a low-pass filter whose cutoff rises with the signal's speed, so a held
pose is steadied and a fast move is not lagged. One filter per joint, on the loop's own timestamps."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class OneEuroConfig:
    min_cutoff_hz: float = 1.0  # cutoff when the joint is still: lower steadies more
    beta: float = 0.05  # how fast the cutoff rises with speed (per deg/s): higher lags less
    d_cutoff_hz: float = 1.0  # cutoff of the speed estimate

    def __post_init__(self) -> None:
        for name in ("min_cutoff_hz", "beta", "d_cutoff_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0) or (name != "beta" and value == 0):
                raise ValueError(f"One Euro {name} must be a finite number > 0 (beta >= 0), got {value!r}")


def _alpha(cutoff_hz: float, dt: float) -> float:
    tau = 1.0 / (2 * math.pi * cutoff_hz)
    return 1.0 / (1.0 + tau / dt)


class OneEuroFilter:
    def __init__(self, config: OneEuroConfig | None = None) -> None:
        self.config = config or OneEuroConfig()
        self._t: float | None = None
        self._x: np.ndarray | None = None
        self._dx: np.ndarray | None = None

    def reset(self) -> None:
        self._t = self._x = self._dx = None

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if self._t is None or t <= self._t:  # first sample, or no time passed: nothing to filter against
            if self._t is None:
                self._t, self._x, self._dx = t, x.copy(), np.zeros_like(x)
            return self._x.copy()
        c = self.config
        dt = t - self._t
        dx = (x - self._x) / dt
        self._dx = self._dx + _alpha(c.d_cutoff_hz, dt) * (dx - self._dx)
        cutoff = c.min_cutoff_hz + c.beta * np.abs(self._dx)
        alpha = 1.0 / (1.0 + (1.0 / (2 * np.pi * cutoff)) / dt)
        self._x = self._x + alpha * (x - self._x)
        self._t = t
        return self._x.copy()
