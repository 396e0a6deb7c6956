"""Resampling: anti-aliasing, exact output times, gaps, rotations with slerp."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from maaip.data.resample import lowpass_sos, output_times, resample_positions, resample_rotations
from maaip.errors import MaaipError


def _amplitude(signal: np.ndarray, times: np.ndarray, freq: float) -> float:
    basis = np.stack([np.sin(2 * np.pi * freq * times), np.cos(2 * np.pi * freq * times)], axis=1)
    coef = np.linalg.lstsq(basis, signal, rcond=None)[0]
    return float(np.hypot(*coef))


def test_sine_keeps_its_amplitude_and_40_hz_is_killed() -> None:
    t = np.arange(0, 10, 1 / 200)
    p = np.full((len(t), 2, 3), 1.25)
    p[:, 0, 0] = np.sin(2 * np.pi * 5 * t)
    p[:, 1, 0] = np.sin(2 * np.pi * 5 * t) + 0.5 * np.sin(2 * np.pi * 40 * t)  # would alias to 10 Hz
    out, times = resample_positions(p, t, 30.0)
    assert out.dtype == np.float32 and out.shape == (300, 2, 3)
    inner = slice(15, -15)  # away from the clip ends
    for m in range(2):
        assert _amplitude(out[inner, m, 0], times[inner], 5.0) == pytest.approx(1.0, abs=0.02)
        assert _amplitude(out[inner, m, 0], times[inner], 10.0) < 0.01  # the 40 Hz alias
    residual = out[inner, 1, 0] - np.sin(2 * np.pi * 5 * times[inner])
    assert np.abs(residual).max() < 0.02
    assert np.allclose(out[:, :, 1:], 1.25, atol=1e-5)  # constants stay put


def test_output_times_are_exact_multiples_from_the_first_timestamp() -> None:
    t = 3.7 + np.arange(0, 481) / 120.0  # 4 s at 120 Hz starting at 3.7 s
    times = output_times(t, 30.0)
    assert times[0] == 3.7 and len(times) == 121
    assert np.allclose(np.diff(times), 1 / 30.0, atol=1e-12)
    p = np.zeros((len(t), 1, 3))
    p[:, 0, 0] = t  # a ramp survives filtering and interpolation exactly
    out, times = resample_positions(p, t, 30.0)
    assert np.allclose(out[:, 0, 0], times, atol=1e-4)


@pytest.mark.parametrize("rate_in", [25.0, 50.0, 60.0, 100.0, 120.0, 200.0])
def test_any_source_rate(rate_in: float) -> None:
    t = np.arange(0, 4, 1 / rate_in)
    p = np.zeros((len(t), 1, 3))
    p[:, 0, 2] = 0.2 * np.sin(2 * np.pi * 1.5 * t)
    out, times = resample_positions(p, t, 30.0, rate_in)
    assert np.abs(out[3:-3, 0, 2] - 0.2 * np.sin(2 * np.pi * 1.5 * times[3:-3])).max() < 0.004
    assert (lowpass_sos(rate_in, 30.0) is None) == (rate_in <= 30.0)


def test_gaps_stay_gaps() -> None:
    t = np.arange(0, 3, 1 / 200)
    p = np.zeros((len(t), 2, 3))
    p[:, :, 0] = np.sin(t)[:, None]
    p[200:300, 1] = np.nan
    out, times = resample_positions(p, t, 30.0)
    gap = (times > 0.99) & (times < 1.5)
    assert np.isnan(out[gap, 1]).all() and np.isfinite(out[:, 0]).all()
    ok = np.isfinite(out[:, 1, 0])
    assert np.abs(out[ok, 1, 0] - np.sin(times[ok])).max() < 0.01
    with pytest.raises(MaaipError):
        resample_positions(p, t, 0.0)


def test_rotations_are_slerped_and_unit() -> None:
    t = np.arange(0, 3, 1 / 120)
    angle = 1.2 * t  # constant angular velocity about a tilted axis
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    rots = Rotation.from_rotvec(angle[:, None] * axis)
    q = rots.as_quat()[:, [3, 0, 1, 2]][:, None, :]  # (w, x, y, z)
    q[::7] *= -1  # sign flips are the same rotation
    out = resample_rotations(q, t, 30.0)
    times = output_times(t, 30.0)
    expect = Rotation.from_rotvec((1.2 * times)[:, None] * axis)
    got = Rotation.from_quat(out[:, 0].astype(np.float64)[:, [1, 2, 3, 0]])
    assert np.allclose(np.linalg.norm(out, axis=2), 1.0, atol=1e-5)
    err = (got * expect.inv()).magnitude()
    assert err[2:-2].max() < 1e-3


@pytest.mark.parametrize("rate_in", [200.0, 1000.0])
def test_a_clips_first_and_last_frames_keep_slow_motion(rate_in: float) -> None:
    """A 1 Hz, 30 cm swing (well inside the pass band) comes out unchanged at the clip's ends:
    with scipy's default 15 samples of padding the filter had not settled there, and the end
    frames were 1.6 mm (200 Hz) and 30 mm (1000 Hz) off, at every clip start and end."""
    t = np.arange(int(3 * rate_in)) / rate_in
    swing = 0.3 * np.sin(2 * np.pi * t + 0.7)
    positions = np.stack([swing, np.zeros_like(t), np.full_like(t, 1.0)], axis=1)[:, None, :]
    out, times = resample_positions(positions, t, 30.0, rate_in)
    expected = 0.3 * np.sin(2 * np.pi * times + 0.7)
    error = np.abs(out[:, 0, 0] - expected)
    assert error.max() < 2e-4  # 0.2 mm: what the interpolation leaves at 200 Hz (0.11 mm at the last frame)
