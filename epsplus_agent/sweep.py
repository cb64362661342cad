"""A whole sonar sweep at once: the exact traversal of :mod:`geometry`, vectorised over rays.

A 72-beam sweep is the hot path of every run: the emulator casts it against the hidden map,
the agent turns it into cells, the offline harness does both at every step. Ray by ray in
Python that costs over a millisecond a sweep; here each ray's grid-line crossings are laid out
as one row of an array, so a sweep costs about a tenth of that. The rules are exactly those of
:func:`geometry.cast_ray` and :func:`geometry.ray_cells` (the tests hold the two to each other).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .geometry import MIN_CHORD


def _pieces(origin, bearings, lengths):
    """Per ray: piece start/end parameters (t in [0, 1]) and the cell of each piece.

    Returns ``(t0, t1, rows, cols, valid)`` arrays of shape (rays, pieces); ``valid`` marks
    pieces of positive length. The arrays are a handful of elements a ray, so numpy's cost per
    call is the cost: both axes are worked as one (2, rays) array, in the fewest steps that give
    the same floats (no ``isclose``, no ``errstate``: each was several microseconds a sweep, and
    a run casts hundreds of thousands).
    """
    rad = np.radians(np.asarray(bearings, dtype=float))
    u = np.stack([np.sin(rad), -np.cos(rad)])  # (x, y) per ray
    # exact axis directions: sin(180°) is 1e-16, which would invent crossings far away
    u[np.abs(u) <= 1e-12] = 0.0
    length = np.broadcast_to(np.asarray(lengths, dtype=float), rad.shape)
    n = int(np.ceil(length.max(initial=0.0))) + 2
    d = u * length  # (2, rays)
    p = np.asarray(origin, dtype=float)[:, None]  # (2, 1)
    t = np.empty((rad.size, 2 * n + 2))
    t[:, 0], t[:, -1] = 0.0, 1.0
    t[:, 1:-1] = _axis_crossings(p, d, np.arange(n)).transpose(1, 0, 2).reshape(rad.size, 2 * n)
    t.sort(axis=1)
    t0, t1 = t[:, :-1], t[:, 1:]
    t1_finite = np.where(np.isfinite(t1), t1, 0.0)
    valid = t1_finite - t0 > 1e-12  # an infinite end gives 0 - t0 <= 0: invalid, as it must be
    tm = np.where(valid, 0.5 * (t0 + t1_finite), 0.0)
    cols, rows = np.floor(p[:, :, None] + tm[None] * d[:, :, None]).astype(np.int64)
    return t0, t1, rows, cols, valid


def _axis_crossings(p: np.ndarray, d: np.ndarray, j: np.ndarray) -> np.ndarray:
    """t in (0, 1) where p + t*d crosses integer lines (inf where it does not), shape (2, rays, n)
    for p (2, 1) and d (2, rays): x and y at once.

    A ray parallel to an axis divides by 1 instead of 0 (no warning to silence) and is then
    all inf there, as every t outside (0, 1) is.
    """
    ahead = d > 0
    first = np.where(ahead, np.floor(p) + 1, np.ceil(p) - 1)
    k = first[:, :, None] + np.where(ahead, 1, -1)[:, :, None] * j
    flat = d == 0
    t = (k - p[:, :, None]) / np.where(flat, 1.0, d)[:, :, None]
    t[flat[:, :, None] | ~(t > 0) | ~(t < 1)] = np.inf
    return t


def _blocked_at(blocked: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """``blocked[rows, cols]``, True outside the array. (A negative index seen as unsigned is
    huge, so one comparison an axis tells inside from out: a mask and a masked gather were
    most of a sweep's cost.)"""
    h, w = blocked.shape
    inside = (rows.view(np.uint64) < h) & (cols.view(np.uint64) < w)
    out = np.ravel(blocked).take(np.where(inside, rows * w + cols, 0)).astype(bool, copy=False)
    out |= ~inside
    return out


def cast_rays(blocked: np.ndarray, origin: tuple[float, float], bearings, max_range: float) -> np.ndarray:
    """Distances (grid units) to the first blocked cell along each bearing (max_range if none).

    Outside the array counts as blocked, as in :func:`geometry.cast_ray`. In open water (no
    blocked cell and no map edge within reach) every ray is ``max_range``, exactly: a ray only
    enters cells within ``max_range`` of the origin, so the window round it settles the sweep.
    """
    if _open_water(blocked, origin, max_range):
        return np.full(len(bearings), float(max_range))
    t0, _t1, rows, cols, valid = _pieces(origin, bearings, max_range)
    hit = valid & _blocked_at(blocked, rows, cols)
    first = np.where(hit.any(axis=1), np.argmax(hit, axis=1), -1)
    dist = np.full(len(first), float(max_range))
    got = first >= 0
    dist[got] = t0[got, first[got]] * max_range
    return dist


def _open_water(blocked: np.ndarray, origin: tuple[float, float], reach: float) -> bool:
    """No blocked cell and no edge in the square of cells within ``reach`` of ``origin``."""
    x, y = origin
    c0, c1, r0, r1 = (math.floor(v) for v in (x - reach, x + reach, y - reach, y + reach))
    h, w = blocked.shape
    return r0 >= 0 and c0 >= 0 and r1 < h and c1 < w and not blocked[r0:r1 + 1, c0:c1 + 1].any()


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
    clipped = _clipped_before(valid, chord, hit_index, 2 * tolerance)
    return rows, cols, seen, has_hit, rows[ray, hit_index], cols[ray, hit_index], count == 1, clipped


def _clipped_before(valid: np.ndarray, chord: np.ndarray, hit_index: np.ndarray, short: float) -> np.ndarray:
    """Per ray: did it cross the cell before the one it blames for less than ``short``?

    Then it only clipped that cell's corner, and its echo, a little range noise further on,
    may as well have come from that cell: which of the two echoed cannot be told. A beam that
    hit a wall a centimetre or two from the corner where it meets another diagonally ended in
    the free cell tucked between them, which no beam from that side passes through: two such
    echoes walled the cell (27, 3) of random-32 for good, and it was never covered. (The
    vehicle's own cell is never the one that echoed: it is there.)
    """
    before = valid & (np.arange(valid.shape[1])[None, :] < hit_index[:, None])
    before[:, 0] = False
    prev = valid.shape[1] - 1 - np.argmax(before[:, ::-1], axis=1)
    return before.any(axis=1) & (chord[np.arange(len(prev)), prev] < short)


def sweep_cells(origin: tuple[float, float], bearings, distances, max_range: float,
                tolerance: float = 1e-6) -> tuple[set, set]:
    """Cells seen free and cells hit by a sweep of readings (grid units), where the obstacle wins.

    The rules of :func:`geometry.ray_cells`, for every ray at once: free cells are entered more
    than ``tolerance`` before the echo; the hit is the cell entered at the one crossing within
    ``tolerance`` of the echo (the cell at ``distance + tolerance`` if none); two such crossings
    make the echo ambiguous and claim no obstacle. Right for exact readings (the offline
    harness); noisy ones are weighed against each other with :func:`sweep_evidence`.
    """
    rows, cols, seen, has_hit, hr, hc, _consistent, _clipped = _classify(origin, bearings, distances, max_range,
                                                                         tolerance)
    hits = set(zip(hr[has_hit].tolist(), hc[has_hit].tolist()))
    free = set(zip(rows[seen].tolist(), cols[seen].tolist())) - hits
    return free, hits


def sweep_evidence(origin: tuple[float, float], bearings, distances, max_range: float,
                   tolerance: float = 1e-6, stray_weight: float = 0.5) -> SweepEvidence:
    """Per-cell counts of a sweep (grid units), cell by cell as :func:`sweep_cells` sees them.

    A ray passes each cell it entered more than ``tolerance`` before its echo (every cell it
    crossed, if it saw nothing), except the one it blames; it blames the cell entered at the one
    crossing within ``tolerance`` of the echo (weight 1), or else, a stray echo, the cell at
    ``distance + tolerance`` (weight ``stray_weight``); an ambiguous echo blames nothing, and
    nor does one whose ray only clipped the cell before it (:func:`_clipped_before`).
    """
    rows, cols, seen, has_hit, hr, hc, consistent, clipped = _classify(origin, bearings, distances, max_range, tolerance)
    has_hit &= ~(consistent & clipped)
    # a ray does not pass the cell its echo came from (a stray echo's cell is entered before d - tolerance)
    seen &= ~(has_hit[:, None] & (rows == hr[:, None]) & (cols == hc[:, None]))
    blames: dict = {}
    for cell, w in zip(zip(hr[has_hit].tolist(), hc[has_hit].tolist()),
                       np.where(consistent, 1.0, stray_weight)[has_hit].tolist()):
        blames[cell] = blames.get(cell, 0.0) + w
    return SweepEvidence(_passes(rows, cols, seen), blames)


def _passes(rows: np.ndarray, cols: np.ndarray, seen: np.ndarray) -> dict:
    """How many rays pass each cell, counting a ray once however many (zero-length-separated)
    pieces it has there; cells in (row, col) order. A (rays, cells of the sweep's bounding box)
    mark array, not two sorts (``np.unique``): a sweep spans a few cells, so it is small."""
    ray = np.broadcast_to(np.arange(len(rows))[:, None], rows.shape)[seen]
    r, c = rows[seen], cols[seen]
    if r.size == 0:
        return {}
    r0, c0 = int(r.min()), int(c.min())
    span_c = int(c.max()) - c0 + 1
    key = (r - r0) * span_c + (c - c0)
    mark = np.zeros((len(rows), int(key.max()) + 1), dtype=bool)
    mark[ray, key] = True
    n = mark.sum(axis=0)
    got = np.flatnonzero(n)
    return {(k // span_c + r0, k % span_c + c0): m for k, m in zip(got.tolist(), n[got].tolist())}
