"""Helpers of the batched twins (``hdd_plant.batch``, ``hdd_controller.batch``,
``hdd_nn.batch``): many runs advanced as one numpy state."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def shared_or_array(values: Sequence[float]) -> float | np.ndarray:
    """``values[0]`` if every run has the same value, else an array of shape (n_runs,).

    A shared coefficient stays a Python float, so a batch whose runs all share it does the very
    arithmetic of the scalar object (bit for bit); the element-wise arithmetic is the same.
    """
    return values[0] if all(v == values[0] for v in values) else np.array(values, dtype=float)
