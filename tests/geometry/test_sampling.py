"""Farthest-point picks on cases whose answer is known by hand."""

import numpy as np

from drawover.geometry.sampling import farthest_point_order


def test_points_on_a_line_pick_the_far_end_then_the_middle():
    xy = np.stack([np.arange(11.0), np.zeros(11)], axis=1)
    assert farthest_point_order(xy, 3) == [0, 10, 5]
    assert farthest_point_order(xy, 2, first=4) == [4, 10]
    assert farthest_point_order(xy, 50)[:3] == [0, 10, 5] and len(farthest_point_order(xy, 50)) == 11


def test_scale_makes_points_count_as_farther():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    assert farthest_point_order(xy, 2) == [0, 2]
    assert farthest_point_order(xy, 2, scale=np.array([1.0, 10.0, 1.0])) == [0, 1]
    assert farthest_point_order(np.zeros((0, 2)), 3) == []
