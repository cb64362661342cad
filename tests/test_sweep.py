"""The vectorised sweep must agree exactly with the one-ray reference functions."""
import numpy as np
from hypothesis import given, settings, strategies as st

from epsplus_agent.geometry import cast_ray, ray_cells
from epsplus_agent.sweep import cast_rays, sweep_cells

BEARINGS = [5.0 * k for k in range(72)]


@settings(max_examples=120, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, 15), st.integers(0, 15), st.floats(0.05, 0.95),
       st.floats(0.05, 0.95), st.floats(0.5, 7.0), st.sampled_from([0.0, 0.01, 0.3]))
def test_cast_rays_matches_cast_ray(seed, c, r, fx, fy, max_range, density):
    """Anywhere on the map, open water (nothing in reach: the shortcut) or not, and the edge;
    off the grid lines (a ray along one from a corner has no one cell to be in)."""
    rng = np.random.default_rng(seed)
    g = rng.random((16, 16)) < density
    x, y = c + fx, r + fy
    origin = (x, y)
    g[int(y), int(x)] = False
    got = cast_rays(g, origin, BEARINGS, max_range)
    want = [cast_ray(g, origin, b, max_range) for b in BEARINGS]
    assert np.allclose(got, want, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.05, 0.95), st.floats(0.05, 0.95),
       st.floats(-0.01, 0.01), st.sampled_from([1e-6, 0.02, 0.05]))
def test_sweep_cells_matches_ray_cells(seed, fx, fy, error, tol):
    rng = np.random.default_rng(seed)
    g = rng.random((16, 16)) < 0.3
    g[8, 8] = False
    origin = (8 + fx, 8 + fy)
    d = np.maximum(cast_rays(g, origin, BEARINGS, 5.0) + np.where(np.arange(72) % 3 == 0, error, 0.0), 0.0)
    d = np.where(d >= 5.0 - 1e-9, 5.0, d)
    free, hits = sweep_cells(origin, BEARINGS, d, 5.0, tol)
    want_free, want_hits = set(), set()
    for b, dist in zip(BEARINGS, d):
        f, h = ray_cells(origin, b, float(dist), 5.0, tol)
        want_free.update(f)
        if h is not None:
            want_hits.add(h)
    assert hits == want_hits
    assert free == want_free - want_hits
