"""The task's definitions, each in one place: used by both envs, evaluation and the reports."""

from __future__ import annotations

import math


def standard_error(p: float, n: int) -> float:
    """Binomial standard error ``sqrt(p (1 - p) / n)`` of a success ratio ``p`` over ``n`` runs."""
    if n < 1:
        raise ValueError(f"standard error needs n >= 1, got {n}")
    return float(math.sqrt(p * (1.0 - p) / n))
