"""Arrays an optimiser run reuses from one swarm evaluation to the next.

A swarm's sampled paths and segments, and the planes of samples the cost terms work on, are
100-700 kB each: over glibc's threshold (128 kB) for handing memory back to the system, so,
allocated afresh at every evaluation, each costs a page fault per 4 kB it touches (measured: a
third of the planning time).  One :class:`Scratch` per run (not shared between threads) keeps
them instead.  What is written into it lasts only until the next evaluation writes it again.
"""

from __future__ import annotations

import math

import numpy as np


class Scratch:
    """Named arrays: each name holds one flat buffer, grown when a larger shape is asked for, of
    which every request gets a C-contiguous view."""

    def __init__(self) -> None:
        self._buffers: dict[tuple, np.ndarray] = {}

    def array(self, name: str, shape: tuple[int, ...], dtype=float) -> np.ndarray:
        """A C-contiguous array of this shape and dtype (contents undefined) in buffer ``name``
        (one buffer per name and dtype)."""
        size = math.prod(shape)
        key = (name, dtype)
        buf = self._buffers.get(key)
        if buf is None or buf.size < size:
            buf = self._buffers[key] = np.empty(max(size, 1), dtype=dtype)
        return buf[:size].reshape(shape)


def empty(scratch: Scratch | None, name: str, shape: tuple[int, ...], dtype=float) -> np.ndarray:
    """``scratch``'s array ``name``, or a new one without a scratch."""
    return np.empty(shape, dtype=dtype) if scratch is None else scratch.array(name, shape, dtype)
