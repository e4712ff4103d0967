"""Metrics on constructed series with known answers."""

import math

import numpy as np
import pytest

from mpcbench.control.metrics import time_summary_ms, tracking_metrics
from mpcbench.spec.references import shift_yaw_window, wrap_angle


def test_position_rmse_and_me():
    X = np.zeros((4, 8))
    Xr = np.zeros((4, 8))
    Xr[:, 0] = [3, 0, 0, 0]
    Xr[:, 1] = [4, 0, 1, 0]  # errors 5, 0, 1, 0
    m = tracking_metrics(X, Xr, 3, 3)
    assert m["pos_rmse"] == pytest.approx(math.sqrt((25 + 1) / 4))
    assert m["pos_me"] == pytest.approx(5.0)


def test_yaw_error_wraps_across_pi():
    X = np.zeros((2, 8))
    Xr = np.zeros((2, 8))
    X[:, 3] = [math.pi - 0.1, -math.pi + 0.05]
    Xr[:, 3] = [-math.pi + 0.1, math.pi - 0.05]  # true differences 0.2 and 0.1
    m = tracking_metrics(X, Xr, 3, 3)
    assert m["yaw_me"] == pytest.approx(0.2)
    assert m["yaw_rmse"] == pytest.approx(math.sqrt((0.04 + 0.01) / 2))


def test_wrap_angle_range():
    a = np.array([-7.0, -math.pi, 0.0, math.pi, 7.0])
    w = wrap_angle(a)
    assert np.all(w >= -math.pi) and np.all(w < math.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-15)


def test_yaw_window_shift_toward_measurement():
    xr = np.zeros((3, 8))
    xr[:, 3] = [0.1, 0.2, 0.3]
    out = shift_yaw_window(xr, 4 * math.pi + 0.05, 3)
    np.testing.assert_allclose(out[:, 3], np.array([0.1, 0.2, 0.3]) + 4 * math.pi)


def test_time_summary_excludes_first_step():
    s = time_summary_ms([1.0] + [0.001] * 99 + [0.002])
    assert s["first"] == 1000.0 and s["max"] == pytest.approx(2.0) and s["median"] == pytest.approx(1.0)
