"""A whole sonar sweep at once: the exact traversal of :mod:`geometry`, vectorised over rays.

A 72-beam sweep is the hot path of every run: the emulator casts it against the hidden map,
the agent turns it into cells, the offline harness does both at every step. Ray by ray in
Python that costs over a millisecond a sweep; here each ray's grid-line crossings are laid out
as one row of an array, so a sweep costs about a tenth of that. The rules are exactly those of
:func:`geometry.cast_ray` and :func:`geometry.ray_cells` (the tests hold the two to each other).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import MIN_CHORD


def _pieces(origin, bearings, lengths):
    """Per ray: piece start/end parameters (t in [0, 1]) and the cell of each piece.

    Returns ``(t0, t1, rows, cols, valid)`` arrays of shape (rays, pieces); ``valid`` marks
    pieces of positive length.
    """
    ox, oy = origin
    rad = np.radians(np.asarray(bearings, dtype=float))
    ux, uy = np.sin(rad), -np.cos(rad)
    # exact axis directions: sin(180°) is 1e-16, which would invent crossings far away
    ux[np.isclose(ux, 0.0, atol=1e-12)] = 0.0
    uy[np.isclose(uy, 0.0, atol=1e-12)] = 0.0
    length = np.broadcast_to(np.asarray(lengths, dtype=float), rad.shape)
    n = int(np.ceil(length.max(initial=0.0))) + 2
    j = np.arange(n)
    tx = _axis_crossings(ox, ux * length, j)
    ty = _axis_crossings(oy, uy * length, j)
    t = np.concatenate([np.zeros((rad.size, 1)), tx, ty, np.ones((rad.size, 1))], axis=1)
    t.sort(axis=1)
    t0, t1 = t[:, :-1], t[:, 1:]
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(t1) & (t1 - t0 > 1e-12)
    tm = np.where(valid, 0.5 * (t0 + np.where(np.isfinite(t1), t1, 0.0)), 0.0)
    cols = np.floor(ox + tm * (ux * length)[:, None]).astype(np.int64)
    rows = np.floor(oy + tm * (uy * length)[:, None]).astype(np.int64)
    return t0, t1, rows, cols, valid


def _axis_crossings(p: float, d: np.ndarray, j: np.ndarray) -> np.ndarray:
    """t in (0, 1) where p + t*d crosses integer lines (inf where it does not), shape (rays, n)."""
    first = np.where(d > 0, np.floor(p) + 1, np.ceil(p) - 1)
    k = first[:, None] + np.where(d > 0, 1, -1)[:, None] * j[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (k - p) / d[:, None]
    t[(d == 0)[:, None] | ~(t > 0) | ~(t < 1)] = np.inf
    return t


def _blocked_at(blocked: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    h, w = blocked.shape
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    out = np.ones(rows.shape, dtype=bool)
    out[inside] = blocked[rows[inside], cols[inside]]
    return out


def cast_rays(blocked: np.ndarray, origin: tuple[float, float], bearings, max_range: float) -> np.ndarray:
    """Distances (grid units) to the first blocked cell along each bearing (max_range if none).

    Outside the array counts as blocked, as in :func:`geometry.cast_ray`.
    """
    t0, _t1, rows, cols, valid = _pieces(origin, bearings, max_range)
    hit = valid & _blocked_at(blocked, rows, cols)
    first = np.where(hit.any(axis=1), np.argmax(hit, axis=1), -1)
    dist = np.full(len(first), float(max_range))
    got = first >= 0
    dist[got] = t0[got, first[got]] * max_range
    return dist


@dataclass(frozen=True)
class SweepEvidence:
    """What each beam of a sweep says about each cell, before any two beams are reconciled.

    ``passes[c]``: beams that went through ``c`` clearly before their echo (or saw nothing);
    ``blames[c]``: beams whose echo came from ``c``, at ``c``'s boundary within the tolerance
    (*consistent*, weight 1) or in its middle (*stray*, weight ``stray_weight``: whole-cell
    obstacles echo at a boundary, so such an echo is noise beyond the tolerance, a spurious
    echo or a pose error).
    """

    passes: dict
    blames: dict


def _classify(origin, bearings, distances, max_range: float, tolerance: float):
    """Per ray and piece: seen free; per ray: the piece blamed (if any) and whether consistent."""
    d = np.asarray(distances, dtype=float)
    echo = d < max_range - 1e-9
    reach = np.where(echo, d + tolerance, float(max_range))
    t0, t1, rows, cols, valid = _pieces(origin, bearings, reach)
    start = t0 * reach[:, None]
    chord = (np.where(np.isfinite(t1), t1, 0.0) - t0) * reach[:, None]
    first = np.zeros_like(valid)
    first[:, 0] = True  # the vehicle's own cell: it is there
    seen = valid & (first | (chord >= MIN_CHORD)) & np.where(echo[:, None], start < (d - tolerance)[:, None],
                                                              chord > 1e-6)
    near = valid & echo[:, None] & (np.abs(start - d[:, None]) <= tolerance)
    near[:, 0] = False  # the origin's piece starts at 0, not at a crossing
    count = near.sum(axis=1)
    last_valid = valid.shape[1] - 1 - np.argmax(valid[:, ::-1], axis=1)
    hit_index = np.where(count == 1, np.argmax(near, axis=1), last_valid)
    has_hit = echo & (count <= 1)
    ray = np.arange(len(d))
    return rows, cols, seen, has_hit, rows[ray, hit_index], cols[ray, hit_index], count == 1


def sweep_cells(origin: tuple[float, float], bearings, distances, max_range: float,
                tolerance: float = 1e-6) -> tuple[set, set]:
    """Cells seen free and cells hit by a sweep of readings (grid units), where the obstacle wins.

    The rules of :func:`geometry.ray_cells`, for every ray at once: free cells are entered more
    than ``tolerance`` before the echo; the hit is the cell entered at the one crossing within
    ``tolerance`` of the echo (the cell at ``distance + tolerance`` if none); two such crossings
    make the echo ambiguous and claim no obstacle. Right for exact readings (the offline
    harness); noisy ones are weighed against each other with :func:`sweep_evidence`.
    """
    rows, cols, seen, has_hit, hr, hc, _consistent = _classify(origin, bearings, distances, max_range, tolerance)
    hits = set(zip(hr[has_hit].tolist(), hc[has_hit].tolist()))
    free = set(zip(rows[seen].tolist(), cols[seen].tolist())) - hits
    return free, hits


def sweep_evidence(origin: tuple[float, float], bearings, distances, max_range: float,
                   tolerance: float = 1e-6, stray_weight: float = 0.5) -> SweepEvidence:
    """Per-cell counts of a sweep (grid units), cell by cell as :func:`sweep_cells` sees them.

    A ray passes each cell it entered more than ``tolerance`` before its echo (every cell it
    crossed, if it saw nothing), except the one it blames; it blames the cell entered at the one
    crossing within ``tolerance`` of the echo (weight 1), or else, a stray echo, the cell at
    ``distance + tolerance`` (weight ``stray_weight``); an ambiguous echo blames nothing.
    """
    rows, cols, seen, has_hit, hr, hc, consistent = _classify(origin, bearings, distances, max_range, tolerance)
    # a ray does not pass the cell its echo came from (a stray echo's cell is entered before d - tolerance)
    seen &= ~(has_hit[:, None] & (rows == hr[:, None]) & (cols == hc[:, None]))
    blames: dict = {}
    for cell, w in zip(zip(hr[has_hit].tolist(), hc[has_hit].tolist()),
                       np.where(consistent, 1.0, stray_weight)[has_hit].tolist()):
        blames[cell] = blames.get(cell, 0.0) + w
    # each ray passes a cell once, however many (zero-length-separated) pieces it has there
    r0, c0 = int(rows.min(initial=0)), int(cols.min(initial=0))
    span_c = int(cols.max(initial=0)) - c0 + 1
    key = (rows - r0) * span_c + (cols - c0)
    cells = int(key.max(initial=0)) + 1
    per_ray = np.unique((np.arange(len(rows))[:, None] * cells + key)[seen]) % cells
    got, n = np.unique(per_ray, return_counts=True)
    passes = {(int(k // span_c) + r0, int(k % span_c) + c0): int(m) for k, m in zip(got.tolist(), n.tolist())}
    return SweepEvidence(passes, blames)
