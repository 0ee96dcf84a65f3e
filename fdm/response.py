"""Step-response measures of recorded time histories (pure numpy).

Used by the tests that hold the autopilot to its tracking numbers, and by any
comparison that reports them.  Arrays are time histories of one signal,
shape ``(T,)``, with strictly increasing times.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def _after(
    time_s: FloatArray, signal: FloatArray, step_time_s: float
) -> tuple[FloatArray, FloatArray]:
    t = np.asarray(time_s, dtype=np.float64)
    y = np.asarray(signal, dtype=np.float64)
    if t.ndim != 1 or t.shape != y.shape:
        raise ValueError(f"time_s and signal must have equal shapes (T,), got {t.shape}, {y.shape}")
    mask = t >= step_time_s
    if not mask.any():
        raise ValueError(f"no samples at or after the step time {step_time_s} s")
    return t[mask], y[mask]


def settling_time_s(
    time_s: FloatArray, signal: FloatArray, target: float, tolerance: float, step_time_s: float
) -> float:
    """Time from ``step_time_s`` until ``signal`` stays within ``target +- tolerance``.

    "Stays" means up to the end of the record; ``inf`` when the last sample is
    outside the band.  Units of ``time_s`` (s); ``signal``, ``target`` and
    ``tolerance`` share one unit.
    """
    t, y = _after(time_s, signal, step_time_s)
    outside = np.abs(y - target) > tolerance
    if not outside.any():
        return 0.0
    last = int(np.flatnonzero(outside)[-1])
    if last == len(t) - 1:
        return math.inf
    return float(t[last + 1] - step_time_s)


def overshoot_fraction(
    time_s: FloatArray, signal: FloatArray, initial: float, target: float, step_time_s: float
) -> float:
    """Largest excursion beyond ``target`` after the step, as a fraction of ``|target - initial|``.

    Zero when the signal never passes the target.
    """
    _, y = _after(time_s, signal, step_time_s)
    size = target - initial
    if size == 0.0:
        raise ValueError("overshoot of a zero step is undefined")
    beyond = (y - target) * math.copysign(1.0, size)
    return float(max(0.0, beyond.max()) / abs(size))
