"""Which image file is which logged picture: matched by capture time, the camera's clock unknown.

A GoPro has no GPS and keeps its own clock, so an image's capture time (its EXIF
DateTimeOriginal, to the second, with SubSecTimeOriginal when the camera writes it) is the log's
trigger time (``photos.csv`` ``triggered_t``, UTC epoch s) plus an unknown offset, plus the
trigger's way to the shutter.  :func:`match_times` finds the offset that pairs the most pictures
in order (both sequences are in time order, and a camera takes its pictures in order) and pairs
them, of the pairings with the most pairs the one with the smallest total residual; pictures the camera never took and images the log never asked for stay unpaired.  Pure:
no files (:mod:`gcs.records.photo_tags` reads and writes them).
"""

from __future__ import annotations

from dataclasses import dataclass
from statistics import median

import numpy as np

CANDIDATE_IMAGES = 12  # images whose pairings with every logged picture are tried as the offset


@dataclass(frozen=True)
class TimeMatch:
    """``pairs``: (image index, log index), in order; ``offset_s``: camera clock minus log time
    (s, the median over the pairs); ``worst_s``: the largest residual of a pair (s)."""

    pairs: tuple[tuple[int, int], ...]
    offset_s: float
    worst_s: float


def _greedy(images: list[float], logs: list[float], offset: float, tol: float) -> list[tuple[int, int]]:
    """In-order pairs of images and log times within ``tol`` s once the offset is taken off."""
    pairs, i, j = [], 0, 0
    while i < len(images) and j < len(logs):
        r = images[i] - offset - logs[j]
        if abs(r) <= tol:
            pairs.append((i, j))
            i += 1
            j += 1
        elif r < 0:
            i += 1   # an image before this logged picture: one the log did not ask for
        else:
            j += 1   # a logged picture the camera did not take
    return pairs


def _aligned(images: list[float], logs: list[float], offset: float, tol: float) -> list[tuple[int, int]]:
    """The in-order pairing within ``tol`` s with the most pairs and, of those, the smallest total
    residual (a dynamic programme over both sequences: each image and each logged picture is
    paired or skipped)."""
    n, m = len(images), len(logs)
    big = 1e6
    score = np.zeros((n + 1, m + 1))
    for i in range(n - 1, -1, -1):
        r = np.abs(images[i] - offset - np.asarray(logs))
        for j in range(m - 1, -1, -1):
            best = max(score[i + 1, j], score[i, j + 1])
            if r[j] <= tol:
                best = max(best, big - r[j] + score[i + 1, j + 1])
            score[i, j] = best
    pairs, i, j = [], 0, 0
    while i < n and j < m:
        r = abs(images[i] - offset - logs[j])
        if r <= tol and score[i, j] == big - r + score[i + 1, j + 1]:
            pairs.append((i, j))
            i, j = i + 1, j + 1
        elif score[i, j] == score[i + 1, j]:
            i += 1
        else:
            j += 1
    return pairs


def match_times(images: list[float], logs: list[float], tol_s: float) -> TimeMatch:
    """Pair ``images`` (capture times by the camera's clock, s, ascending) with ``logs`` (trigger
    times, s, ascending): the offset pairing the most within ``tol_s`` (ties: the smallest total
    residual), refined to the median of its pairs' differences."""
    if tol_s <= 0:
        raise ValueError(f"tol_s must be positive (s), not {tol_s}")
    if any(b < a for a, b in zip(images, images[1:])) or any(b < a for a, b in zip(logs, logs[1:])):
        raise ValueError("images and logs must each be in time order")
    if not images or not logs:
        return TimeMatch((), 0.0, 0.0)
    step = max(1, len(images) // CANDIDATE_IMAGES)
    candidates = {round(images[i] - t, 3) for i in range(0, len(images), step) for t in logs}
    best: tuple[int, float, float] | None = None
    for off in sorted(candidates):
        pairs = _greedy(images, logs, off, tol_s)
        resid = sum(abs(images[i] - off - logs[j]) for i, j in pairs)
        if best is None or (len(pairs), -resid) > (best[0], -best[1]):
            best = (len(pairs), resid, off)
    off = best[2]
    pairs = _aligned(images, logs, off, tol_s)
    for _ in range(3):  # the offset from the pairs' median, and the pairing again from it
        if not pairs:
            break
        new_off = float(median(images[i] - logs[j] for i, j in pairs))
        refined = _aligned(images, logs, new_off, tol_s)
        if len(refined) < len(pairs):
            break
        off, pairs = new_off, refined
    worst = max((abs(images[i] - off - logs[j]) for i, j in pairs), default=0.0)
    return TimeMatch(tuple(pairs), float(off), float(worst))


__all__ = ["TimeMatch", "match_times"]
