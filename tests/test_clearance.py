"""Clearance of flown legs: exact distances, and detours that keep the margin."""
import numpy as np
from hypothesis import given, settings, strategies as st

from epsplus_agent.clearance import clearance, safe_route
from epsplus_agent.geometry import cell_centre, segment_blocked


def brute_force(blocked, a, b, samples=400):
    """Distance from the segment to the nearest blocked unit box (outside counts), by sampling."""
    rows, cols = blocked.shape
    pad = np.ones((rows + 2, cols + 2), dtype=bool)
    pad[1:-1, 1:-1] = blocked
    rr, cc = np.nonzero(pad)
    x0, y0 = cc - 1.0, rr - 1.0
    t = np.linspace(0, 1, samples)[:, None]
    px, py = a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])
    dx = np.maximum(np.maximum(x0 - px, px - (x0 + 1)), 0)
    dy = np.maximum(np.maximum(y0 - py, py - (y0 + 1)), 0)
    return float(np.hypot(dx, dy).min())


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_clearance_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    g = rng.random((10, 10)) < 0.25
    free = np.argwhere(~g)
    if len(free) < 2:
        return
    i, j = rng.choice(len(free), 2, replace=False)
    a, b = cell_centre(tuple(free[i])), cell_centre(tuple(free[j]))
    got = clearance(g, a, b, 1.0)
    want = min(brute_force(g, a, b), 1.0)
    assert abs(got - want) < 0.02
    if segment_blocked(g, a, b):
        assert got == 0.0


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_safe_route_keeps_the_margin_or_the_planned_segment(seed):
    rng = np.random.default_rng(seed)
    g = rng.random((12, 12)) < 0.2
    free = [tuple(c) for c in np.argwhere(~g)]
    if len(free) < 2:
        return
    a, b = (free[k] for k in rng.choice(len(free), 2, replace=False))
    if segment_blocked(g, cell_centre(a), cell_centre(b)):
        return  # the planner never asks for a blocked segment
    route = safe_route(g, [a, b], 0.3)
    assert route[0] == a and route[-1] == b
    legs = list(zip(route, route[1:]))
    kept_margin = all(clearance(g, cell_centre(p), cell_centre(q), 0.3) >= 0.3 for p, q in legs)
    assert kept_margin or route == [a, b]
    assert not any(segment_blocked(g, cell_centre(p), cell_centre(q)) for p, q in legs)
