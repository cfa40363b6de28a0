"""Caller-provided state buffers.

Every stateful block (observer, loops, filter) keeps its state in NumPy arrays it owns, or,
when the caller passes one, in a view the caller owns. The in-process runner gives each
follower rows of fleet-wide arrays, so it can record all vehicles with one slice per
quantity; heli-fcs lets each block allocate its own. The arithmetic is the same either way.
"""

from __future__ import annotations

import numpy as np

__all__ = ["buffer"]


def buffer(view: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    """``view`` (zeroed) if given, else a new zero array.

    Raises
    ------
    ValueError
        The view has the wrong shape, is not float64 or not C-contiguous (kernels index it
        directly).
    """
    if view is None:
        return np.zeros(shape)
    if view.shape != shape or view.dtype != np.float64 or not view.flags.c_contiguous:
        raise ValueError(f"buffer must be a C-contiguous float64 array of shape {shape}, got {view.shape} {view.dtype}")
    view[...] = 0.0
    return view
