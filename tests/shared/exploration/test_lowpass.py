"""Butterworth low-pass: design equals scipy's, measured attenuation equals the analytic gain, reset."""

from __future__ import annotations

import math

import numpy as np
import pytest
from steady_shared.exploration.lowpass import LowPassFilter, butterworth_gain, butterworth_sos

signal = pytest.importorskip("scipy.signal")  # test-only reference (requirements-dev.txt)

RATES = [
    (2.0, 60.0),
    (2.0, 200.0),
    (5.0, 30.0),
    (0.5, 1000.0),
    (20.0, 50.0),
    (15.0, 60.0),
    (9.0, 20.0),
    (9.9, 20.0),
]


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5, 6, 7, 8])
@pytest.mark.parametrize(("cutoff_hz", "sample_hz"), RATES)
def test_coefficients_equal_scipy_butter(order: int, cutoff_hz: float, sample_hz: float) -> None:
    ours = butterworth_sos(order, cutoff_hz, sample_hz)
    ref = signal.butter(order, cutoff_hz, fs=sample_hz, output="sos")
    assert ours.shape == ref.shape == ((order + 1) // 2, 6)
    assert ours.dtype == np.float64
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-10)


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5])
@pytest.mark.parametrize(("cutoff_hz", "sample_hz"), RATES)
def test_gain_formula_equals_the_frequency_response(order: int, cutoff_hz: float, sample_hz: float) -> None:
    freqs = np.linspace(0.0, sample_hz / 2, 57)[:-1]
    _, h = signal.sosfreqz(butterworth_sos(order, cutoff_hz, sample_hz), worN=freqs, fs=sample_hz)
    gains = butterworth_gain(freqs, order=order, cutoff_hz=cutoff_hz, sample_hz=sample_hz)
    np.testing.assert_allclose(gains, np.abs(h), rtol=1e-9, atol=1e-12)
    assert butterworth_gain(cutoff_hz, order=order, cutoff_hz=cutoff_hz, sample_hz=sample_hz) == (
        pytest.approx(1 / math.sqrt(2), rel=1e-12)
    )
    assert butterworth_gain(sample_hz / 2, order=order, cutoff_hz=cutoff_hz, sample_hz=sample_hz) < 1e-12


def _steady_amplitude(y: np.ndarray, freq_hz: float, sample_hz: float) -> float:
    """Amplitude of the ``freq_hz`` sinusoid in ``y`` by least squares on sin and cos."""
    t = np.arange(y.shape[0]) / sample_hz
    basis = np.stack([np.sin(2 * np.pi * freq_hz * t), np.cos(2 * np.pi * freq_hz * t)], axis=1)
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    return float(np.hypot(coef[0], coef[1]))


@pytest.mark.parametrize(
    ("order", "cutoff_hz", "sample_hz", "tone_hz"),
    [
        (2, 2.0, 60.0, 10.0),
        (1, 2.0, 60.0, 10.0),
        (4, 2.0, 60.0, 5.0),
        (3, 5.0, 200.0, 40.0),
        (2, 2.0, 60.0, 1.0),
    ],
)
def test_steady_tone_is_attenuated_by_the_gain(
    order: int, cutoff_hz: float, sample_hz: float, tone_hz: float
) -> None:
    n = int(sample_hz * 20)  # 20 s; the transient of a >= 2 Hz filter is gone well within the first 10 s
    t = np.arange(n) / sample_hz
    amplitude = np.array([1.0, 0.5])
    x = amplitude[None, :] * np.sin(2 * np.pi * tone_hz * t)[:, None]
    lpf = LowPassFilter(2, cutoff_hz=cutoff_hz, sample_hz=sample_hz, order=order)
    y = np.array([lpf(xi) for xi in x], dtype=np.float64)
    steady = slice(n // 2, n)
    expected = butterworth_gain(tone_hz, order=order, cutoff_hz=cutoff_hz, sample_hz=sample_hz)
    for j in range(2):
        measured = _steady_amplitude(y[steady, j], tone_hz, sample_hz) / amplitude[j]
        assert measured == pytest.approx(expected, rel=0.01)


def test_the_paper_setting_attenuates_10hz_about_30_times() -> None:
    gain = butterworth_gain(10.0, order=2, cutoff_hz=2.0, sample_hz=60.0)
    assert 0.03 < gain < 0.035


def test_dc_passes_with_gain_one() -> None:
    assert butterworth_gain(0.0, order=3, cutoff_hz=2.0, sample_hz=60.0) == 1.0
    lpf = LowPassFilter(3, cutoff_hz=2.0, sample_hz=60.0, order=3)
    level = np.array([0.3, -1.5, 2.0])
    for _ in range(600):
        out = lpf(level)
    np.testing.assert_allclose(out, level.astype(np.float32), rtol=1e-6)


@pytest.mark.parametrize("order", [1, 2, 5])
def test_filtering_equals_scipy_sosfilt_per_dim(order: int) -> None:
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, size=(300, 3))
    lpf = LowPassFilter(3, cutoff_hz=4.0, sample_hz=100.0, order=order)
    y = np.array([lpf.filter(xi) for xi in x])
    assert y.dtype == np.float32
    ref = signal.sosfilt(signal.butter(order, 4.0, fs=100.0, output="sos"), x, axis=0)
    np.testing.assert_allclose(y, ref, rtol=1e-5, atol=1e-6)


def test_dims_are_independent() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(100, 2))
    both = LowPassFilter(2, sample_hz=60.0)
    alone = LowPassFilter(1, sample_hz=60.0)
    y_both = np.array([both(xi) for xi in x])
    y_alone = np.array([alone(xi[:1]) for xi in x])
    np.testing.assert_array_equal(y_both[:, :1], y_alone)


def test_reset_restores_the_initial_state() -> None:
    rng = np.random.default_rng(2)
    x = rng.normal(size=(50, 2))
    lpf = LowPassFilter(2, sample_hz=60.0, order=3)
    first = np.array([lpf(xi) for xi in x])
    assert np.any(lpf.state != 0)
    lpf.reset()
    np.testing.assert_array_equal(lpf.state, np.zeros_like(lpf.state))
    again = np.array([lpf(xi) for xi in x])
    np.testing.assert_array_equal(first, again)


def test_from_rest_the_command_ramps_up_from_zero() -> None:
    lpf = LowPassFilter(1, cutoff_hz=2.0, sample_hz=60.0)
    outs = np.array([lpf(np.array([1.0]))[0] for _ in range(5)])
    assert 0 < outs[0] < 0.05
    assert np.all(np.diff(outs) > 0)


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_reset_to_a_steady_state(order: int) -> None:
    level = np.array([0.25, -0.8])
    lpf = LowPassFilter(2, cutoff_hz=3.0, sample_hz=50.0, order=order)
    lpf.reset(initial=level)
    zi = signal.sosfilt_zi(lpf.sos)  # [n_sections, 2] for a unit step
    np.testing.assert_allclose(lpf.state, zi[:, :, None] * level[None, None, :], rtol=1e-12, atol=1e-14)
    for _ in range(20):
        np.testing.assert_allclose(lpf(level), level.astype(np.float32), rtol=1e-6)


def test_outputs_are_new_float32_and_properties_read_only() -> None:
    lpf = LowPassFilter(2, sample_hz=60.0)
    a, b = lpf(np.zeros(2)), lpf(np.zeros(2))
    assert a.dtype == np.float32 and a is not b
    with pytest.raises(ValueError):
        lpf.sos[0, 0] = 1.0
    with pytest.raises(ValueError):
        lpf.state[0, 0, 0] = 1.0
    assert lpf.gain(2.0) == pytest.approx(1 / math.sqrt(2))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"cutoff_hz": 30.0}, "Nyquist"),
        ({"cutoff_hz": 45.0}, "Nyquist"),
        ({"cutoff_hz": 0.0}, "cutoff_hz"),
        ({"cutoff_hz": float("inf")}, "cutoff_hz"),
        ({"sample_hz": -60.0}, "sample_hz"),
        ({"order": 0}, "order"),
        ({"order": 2.0}, "order"),
        ({"action_dim": 0}, "action_dim"),
    ],
)
def test_bad_arguments_name_the_field(kwargs: dict[str, object], field: str) -> None:
    args: dict[str, object] = {"action_dim": 2, "sample_hz": 60.0, **kwargs}
    with pytest.raises(ValueError, match=field):
        LowPassFilter(**args)


def test_bad_actions_and_frequencies_are_refused() -> None:
    lpf = LowPassFilter(2, sample_hz=60.0)
    with pytest.raises(ValueError, match="shape"):
        lpf(np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        lpf(np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="initial"):
        lpf.reset(initial=np.zeros(1))
    with pytest.raises(ValueError, match="freq_hz"):
        butterworth_gain(31.0, order=2, cutoff_hz=2.0, sample_hz=60.0)
    with pytest.raises(ValueError, match="freq_hz"):
        butterworth_gain(np.array([-1.0, 1.0]), order=2, cutoff_hz=2.0, sample_hz=60.0)
