"""explain.route: arc length and offset on known paths, and properties of points sampled along polylines."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from explain import route


def test_route_position_is_arc_length_on_the_reference_path():
    # a 10 m x 10 m square, sampled every 1 m, its ends 1 m apart: a loop of 40 m
    side = np.arange(10.0)
    path = np.concatenate([np.stack([side, 0 * side], 1), np.stack([10 + 0 * side, side], 1),
                           np.stack([10 - side, 10 + 0 * side], 1), np.stack([0 * side, 10 - side], 1)])
    path = np.pad(path, ((0, 0), (0, 1)))
    assert route.is_loop(path) and not route.is_loop(path[:20])
    assert route.route_length(path, closed=True) == pytest.approx(40.0)
    points = np.array([[2.5, 0.0, 0.0], [10.0, 3.0, 0.0], [2.5, -2.0, 0.0], [0.0, 0.5, 0.0], [5.0, 11.0, 0.0]])
    arc, offset = route.route_position(points, path)
    np.testing.assert_allclose(arc, [2.5, 13.0, 2.5, 39.5, 25.0])  # the 4th lies on the closing segment
    np.testing.assert_allclose(offset, [0.0, 0.0, 2.0, 0.0, 1.0])
    arc_open, _ = route.route_position(points[:1], path, closed=False, chunk=1)
    np.testing.assert_allclose(arc_open, [2.5])
    # the same place gets the same position whatever frame a traversal starts at
    rolled = np.roll(path, -7, axis=0)
    shift = route.route_position(points[:2], rolled)[0] - route.route_position(points[:2], path)[0]
    np.testing.assert_allclose(np.mod(shift, 40.0), 33.0)


# ---------------------------------------------------------------- properties


def samples_along(path: np.ndarray, segment: np.ndarray, t: np.ndarray, closed: bool
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Points at fraction ``t`` (P,) of segment ``segment`` (P,) of a path (M, 3): (points (P, 3), arc length (P,))."""
    ends = np.concatenate([path[1:], path[:1]]) if closed else path[1:]
    vectors = ends - path[:len(ends)]
    lengths = np.linalg.norm(vectors, axis=1)
    arc0 = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    return path[segment] + t[:, None] * vectors[segment], arc0[segment] + t * lengths[segment]


unit = st.floats(0.0, 1.0, allow_nan=False)
samples = st.lists(st.tuples(st.integers(0, 10 ** 6), unit), min_size=1, max_size=20)


@settings(max_examples=100, deadline=None)
@given(steps=st.lists(st.tuples(st.floats(0.1, 10.0), st.floats(-10.0, 10.0), st.floats(-10.0, 10.0)),
                      min_size=1, max_size=8),
       start=st.tuples(*[st.floats(-1000.0, 1000.0)] * 3), picks=samples, chunk=st.integers(1, 4))
def test_points_sampled_along_an_open_polyline_get_their_arc_length_and_no_offset(steps, start, picks, chunk):
    # x grows along the path, so segments that are not neighbours never come near each other
    path = np.asarray(start) + np.concatenate([[[0.0, 0.0, 0.0]], np.cumsum(steps, axis=0)])
    segment = np.array([s % (len(path) - 1) for s, _ in picks])
    points, expected = samples_along(path, segment, np.array([t for _, t in picks]), closed=False)
    arc, offset = route.route_position(points, path, closed=False, chunk=chunk)
    np.testing.assert_allclose(arc, expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(offset, 0.0, rtol=0, atol=1e-9)
    assert arc.shape == offset.shape == (len(points),)


@settings(max_examples=100, deadline=None)
@given(gaps=st.lists(st.floats(1.0, 5.0), min_size=3, max_size=10), radius=st.floats(1.0, 100.0),
       height=st.floats(-50.0, 50.0), picks=samples)
def test_points_sampled_along_a_closed_convex_loop_get_their_arc_length_and_no_offset(gaps, radius, height, picks):
    # the vertices of a convex polygon in a circle, no two closer than 2 pi / 50 rad: edges meet only at vertices
    angle = 2 * np.pi * np.concatenate([[0.0], np.cumsum(gaps)[:-1]]) / np.sum(gaps)
    path = np.stack([radius * np.cos(angle), radius * np.sin(angle), np.full(len(angle), height)], axis=1)
    segment = np.array([s % len(path) for s, _ in picks])  # the closing segment included
    points, expected = samples_along(path, segment, np.array([t for _, t in picks]), closed=True)
    arc, offset = route.route_position(points, path, closed=True)
    length = route.route_length(path, closed=True)
    wrapped = np.mod(arc - expected + length / 2, length) - length / 2  # the end of the loop is its start
    np.testing.assert_allclose(wrapped, 0.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(offset, 0.0, rtol=0, atol=1e-9)
    assert ((arc >= 0) & (arc <= length + 1e-9)).all()


@settings(max_examples=100, deadline=None)
@given(length=st.floats(0.5, 100.0), x=st.lists(unit, min_size=1, max_size=10),
       side=st.floats(-20.0, 20.0), up=st.floats(-20.0, 20.0))
def test_a_point_beside_a_straight_path_is_its_foot_along_and_its_distance_off(length, x, side, up):
    path = np.array([[0.0, 0.0, 0.0], [length, 0.0, 0.0]])
    points = np.stack([length * np.array(x), np.full(len(x), side), np.full(len(x), up)], axis=1)
    arc, offset = route.route_position(points, path)
    np.testing.assert_allclose(arc, length * np.array(x), rtol=0, atol=1e-9)
    np.testing.assert_allclose(offset, np.hypot(side, up), rtol=1e-12, atol=1e-12)
