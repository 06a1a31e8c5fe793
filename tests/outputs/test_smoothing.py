"""The zero-phase Butterworth of outputs/smoothing.py against the analytic filter: the gain of a
sine is the squared magnitude of the half-order digital Butterworth (bilinear transform), the
phase is zero, a constant velocity passes unchanged, and gaps split the filter."""
import dataclasses

import numpy as np
import pytest

from torchmocap.outputs import ExportError
from torchmocap.outputs.smoothing import butterworth_zero_phase, smooth_run, valid_runs

FPS, CUTOFF = 100.0, 6.0


def analytic_gain(f_hz, fps, cutoff_hz, order):
    """|H(f)|^2 of a digital Butterworth of order/2 (pre-warped analogue prototype), float64."""
    n = order // 2
    wa = np.tan(np.pi * f_hz / fps) / np.tan(np.pi * cutoff_hz / fps)
    return 1.0 / (1.0 + wa ** (2 * n))


def fitted_amplitude_phase(y, t, f_hz):
    """Least-squares amplitude and phase of the f_hz component of y(t)."""
    A = np.stack([np.sin(2 * np.pi * f_hz * t), np.cos(2 * np.pi * f_hz * t)], 1)
    (s, c), *_ = np.linalg.lstsq(A, y, rcond=None)
    return np.hypot(s, c), np.arctan2(c, s)


@pytest.mark.parametrize("order", [2, 4, 8])
@pytest.mark.parametrize("f_hz", [2.0, 6.0, 9.0, 15.0])
def test_sine_gain_is_the_butterworth_magnitude_squared_with_no_phase(order, f_hz):
    t = np.arange(2000) / FPS  # 20 s
    x = np.sin(2 * np.pi * f_hz * t + 0.3)
    y = butterworth_zero_phase(x, FPS, CUTOFF, order)
    mid = slice(300, -300)  # away from the ends
    amp, phase = fitted_amplitude_phase(y[mid], t[mid], f_hz)
    assert amp == pytest.approx(analytic_gain(f_hz, FPS, CUTOFF, order), abs=2e-3)
    if amp > 0.05:
        assert phase == pytest.approx(0.3, abs=1e-3)  # zero phase: the input's own
    if f_hz == 6.0:
        assert amp == pytest.approx(0.5, abs=2e-3)  # -6 dB at the cutoff
    if f_hz == 2.0 and order >= 4:
        assert amp > 0.985  # a third of the cutoff: passes (1 / (1 + 3^-4) = 0.988 at order 4)
    if f_hz == 15.0 and order >= 4:
        assert amp < 0.04  # 2.5 x the cutoff: stopped


def test_no_lag_cross_correlation_peaks_at_zero():
    rng = np.random.default_rng(1)
    t = np.arange(1500) / FPS
    x = np.sin(2 * np.pi * 1.3 * t) + 0.5 * np.sin(2 * np.pi * 0.4 * t + 1) + 0.3 * rng.standard_normal(len(t))
    y = butterworth_zero_phase(x, FPS, CUTOFF)
    xc, yc = x - x.mean(), y - y.mean()
    lags = np.arange(-20, 21)
    corr = [np.dot(xc[20:-20], np.roll(yc, k)[20:-20]) for k in lags]
    assert lags[int(np.argmax(corr))] == 0
    # a causal (forward-only) filter of the same order lags: the test can fail
    from scipy import signal

    fwd = signal.sosfilt(signal.butter(4, CUTOFF / (FPS / 2), output="sos"), x)
    corr_fwd = [np.dot(xc[20:-20], np.roll(fwd - fwd.mean(), k)[20:-20]) for k in lags]
    assert lags[int(np.argmax(corr_fwd))] < -2  # y[i] ~ x[i - d]: the peak at k = -d


def test_constant_velocity_is_unchanged_and_shape_is_kept():
    t = np.arange(200) / FPS
    x = np.stack([100 + 250 * t, -40 * t, 2500 - 10 * t], 1)[:, None, :].repeat(4, axis=1)  # [T, 4, 3]
    y = butterworth_zero_phase(x, FPS, CUTOFF)
    assert y.shape == x.shape
    np.testing.assert_allclose(y[20:-20], x[20:-20], atol=1e-6)
    np.testing.assert_allclose(y, x, atol=1e-4)  # 3 fps / cutoff frames of odd extension: up to the ends


def test_gaps_split_the_filter_and_stay_as_they_are():
    T = 120
    t = np.arange(T) / FPS
    x = (5 + 300 * t)[:, None].repeat(2, axis=1)
    x[40:60] = np.nan  # no estimate
    x[60:] += 1e6  # a jump after the gap: would ring into the first run if the filter bridged it
    valid = np.ones(T, bool)
    valid[90:95] = False  # e.g. state "missing" with values written
    x_missing = x.copy()
    x_missing[90:95] = -7.0
    y = butterworth_zero_phase(x_missing, FPS, CUTOFF, valid=valid)
    assert np.isnan(y[40:60]).all()
    np.testing.assert_array_equal(y[90:95], -7.0)
    for run in (slice(0, 40), slice(60, 90), slice(95, T)):
        np.testing.assert_allclose(y[run], x[run], atol=0.01)  # each run a line, filtered alone
    # frame numbers with a jump end a run as well; runs too short to filter are left as they are
    frames = np.r_[np.arange(0, 30), np.arange(40, 45), np.arange(50, 80)]
    wave = np.sin(frames * 1.3)
    out = butterworth_zero_phase(wave, FPS, CUTOFF, frames=frames)
    np.testing.assert_array_equal(out[30:35], wave[30:35])
    assert np.abs(out[:30] - wave[:30]).max() > 0.1
    assert valid_runs(np.ones(65, bool), frames) == [(0, 30), (30, 35), (35, 65)]


def test_bad_settings_are_errors():
    x = np.zeros(50)
    with pytest.raises(ExportError, match="below half the frame rate"):
        butterworth_zero_phase(x, 25.0, 12.5)
    with pytest.raises(ExportError, match="even number"):
        butterworth_zero_phase(x, 25.0, 5.0, order=3)


@dataclasses.dataclass
class _Run:  # the members of outputs.reader.Run that smooth_run reads
    frames: np.ndarray
    time_s: np.ndarray
    q: np.ndarray
    joints_mm: np.ndarray
    state: list
    angle_columns: np.ndarray
    fps: float = FPS


def test_smooth_run_unwraps_angles_and_skips_frames_without_estimate():
    T = 150
    t = np.arange(T) / FPS
    yaw = 2.6 + 1.2 * t  # through +pi at t ~ 0.45 s
    wrapped = (yaw + np.pi) % (2 * np.pi) - np.pi
    q = np.stack([1000 + 100 * t, wrapped], 1)
    joints = np.stack([1000 + 100 * t, 2 * t, 3 * t], 1)[:, None, :]
    state = ["tracking"] * T
    state[100:110] = ["missing"] * 10
    run = _Run(np.arange(T), t, q, joints, state, np.array([False, True]))
    out, report = smooth_run(run, CUTOFF, 4)
    ok = np.r_[0:100, 110:T]
    np.testing.assert_allclose(out.q[:100, 1], yaw[:100], atol=1e-6)  # continuous, not a 2 pi jump
    assert np.abs(np.diff(out.q[:100, 1])).max() < 0.02
    np.testing.assert_allclose(np.cos(out.q[110:, 1]), np.cos(yaw[110:]), atol=1e-6)
    np.testing.assert_array_equal(out.q[100:110], q[100:110])
    np.testing.assert_allclose(out.joints_mm[ok], joints[ok], atol=1e-6)
    assert (report.runs, report.filtered_frames, report.invalid_frames) == (2, 140, 10)
    assert "cutoff 6 Hz" in report.describe()
