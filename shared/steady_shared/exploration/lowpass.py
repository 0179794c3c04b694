"""Butterworth low-pass filtering of actions, torch- and scipy-free: the paper's real-robot baseline.

On the tendon-driven robot the paper compares gSDE with SAC whose commands go through a hand-crafted
"2 Hz cutoff Butterworth low-pass filter".  This module designs that filter in numpy and runs it
causally, one control step at a time:

* :func:`butterworth_sos` designs an order-``N`` digital Butterworth low-pass with the bilinear
  transform and frequency pre-warping (so the -3 dB point is exactly at ``cutoff_hz``), as
  second-order sections with the same coefficients, section order and pole/zero pairing as
  ``scipy.signal.butter(N, cutoff_hz, fs=sample_hz, output="sos")``;
* :func:`butterworth_gain` is that filter's magnitude response,
  ``1 / sqrt(1 + (tan(pi f / fs) / tan(pi fc / fs)) ** (2N))``;
* :class:`LowPassFilter` filters every action dim independently (direct form II transposed, like
  ``scipy.signal.sosfilt``), in float64, returning float32 actions.

Every frequency is in Hz; ``cutoff_hz`` must lie strictly between 0 and the Nyquist frequency
``sample_hz / 2``.
"""

from __future__ import annotations

import math
from typing import overload

import numpy as np

__all__ = ["LowPassFilter", "butterworth_gain", "butterworth_sos"]


def _check_order(order: int) -> int:
    if isinstance(order, bool) or not isinstance(order, int | np.integer) or order < 1:
        raise ValueError(f"order must be a positive integer, got {order!r}.")
    return int(order)


def _check_positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{name} must be a real number, got {value!r}.")
    out = float(value)
    if not math.isfinite(out) or out <= 0:
        raise ValueError(f"{name} must be a positive finite number of Hz, got {value!r}.")
    return out


def _check_rates(cutoff_hz: float, sample_hz: float) -> tuple[float, float]:
    fc = _check_positive("cutoff_hz", cutoff_hz)
    fs = _check_positive("sample_hz", sample_hz)
    if fc >= fs / 2:
        raise ValueError(
            f"cutoff_hz must be below the Nyquist frequency sample_hz / 2 = {fs / 2!r} Hz, got {cutoff_hz!r}."
        )
    return fc, fs


def _nearest(zeros: list[float], target: complex) -> float:
    """Remove and return the zero closest to ``target`` (first of equals, as scipy's ``argsort``)."""
    idx = min(range(len(zeros)), key=lambda i: abs(zeros[i] - target))
    return zeros.pop(idx)


def butterworth_sos(order: int, cutoff_hz: float, sample_hz: float) -> np.ndarray:
    """Second-order sections ``[n_sections, 6]`` (``b0 b1 b2 a0 a1 a2``, ``a0 = 1``) of a Butterworth filter.

    Design: the analog prototype's poles ``-exp(i pi m / 2N)`` for ``m = -N+1, -N+3, ..., N-1`` are
    scaled to the pre-warped cutoff ``K = tan(pi cutoff_hz / sample_hz)`` and mapped by the
    bilinear transform ``z = (1 + s) / (1 - s)``; the ``N`` zeros go to ``z = -1`` and the gain
    ``K**N / prod(1 - K p)`` makes the DC gain exactly 1.  Sections follow scipy's ``zpk2sos``
    ("nearest" pairing): the pole pair closest to the unit circle is last, each section takes the
    zeros nearest its poles, an odd order adds a pole and a zero at the origin, and the whole gain
    sits in the first section's ``b``.  ``n_sections = ceil(order / 2)``; float64.

    Raises ValueError for an order that is not a positive integer, a non-positive or non-finite
    rate, or a cutoff at or above Nyquist.
    """
    n = _check_order(order)
    fc, fs = _check_rates(cutoff_hz, sample_hz)
    warped = math.tan(math.pi * fc / fs)
    m = np.arange(-n + 1, n, 2)
    analog = -np.exp(1j * np.pi * m / (2 * n)) * warped
    digital = (1 + analog) / (1 - analog)
    gain = float(np.real(warped**n / np.prod(1 - analog)))

    # One pole per conjugate pair (positive imaginary part) plus the real pole(s), as scipy's _cplxreal.
    poles: list[complex] = [complex(p) for p in digital if p.imag > 1e-14 * abs(p)]
    poles += [complex(p.real) for p in digital if abs(p.imag) <= 1e-14 * abs(p)]
    zeros: list[float] = [-1.0] * n
    if n % 2 == 1:
        poles.append(0j)
        zeros.append(0.0)
    n_sections = (n + 1) // 2
    sos = np.zeros((n_sections, 6), dtype=np.float64)
    for si in range(n_sections - 1, -1, -1):
        worst = min(range(len(poles)), key=lambda i: abs(1 - abs(poles[i])))
        p1 = poles.pop(worst)
        if p1.imag != 0:
            a = (1.0, -2.0 * p1.real, p1.real**2 + p1.imag**2)
        else:
            reals = [i for i, p in enumerate(poles) if p.imag == 0]
            p2 = poles.pop(min(reals, key=lambda i: abs(1 - abs(poles[i]))))
            a = (1.0, -(p1.real + p2.real), p1.real * p2.real)
        z1 = _nearest(zeros, p1)
        z2 = _nearest(zeros, p1)
        sos[si] = (1.0, -(z1 + z2), z1 * z2, *a)
    sos[0, :3] *= gain
    return sos


@overload
def butterworth_gain(freq_hz: float, *, order: int, cutoff_hz: float, sample_hz: float) -> float: ...


@overload
def butterworth_gain(
    freq_hz: np.ndarray, *, order: int, cutoff_hz: float, sample_hz: float
) -> np.ndarray: ...


def butterworth_gain(
    freq_hz: float | np.ndarray, *, order: int, cutoff_hz: float, sample_hz: float
) -> float | np.ndarray:
    """Magnitude response ``|H(exp(2 pi i f / fs))|`` of :func:`butterworth_sos`'s filter at ``freq_hz``.

    ``1 / sqrt(1 + (tan(pi f / fs) / tan(pi fc / fs)) ** (2 * order))``: 1 at DC, ``1/sqrt(2)`` at
    the cutoff, 0 at Nyquist.  ``freq_hz`` is a number (result: float) or an array of frequencies in
    ``[0, sample_hz / 2]`` (result: float64 array of the same shape).  Raises ValueError for
    frequencies outside that range or the filter parameters :func:`butterworth_sos` refuses.
    """
    n = _check_order(order)
    fc, fs = _check_rates(cutoff_hz, sample_hz)
    f = np.asarray(freq_hz, dtype=np.float64)
    if not np.isfinite(f).all() or (f < 0).any() or (f > fs / 2).any():
        raise ValueError(f"freq_hz must lie in [0, sample_hz / 2] = [0, {fs / 2!r}] Hz, got {freq_hz!r}.")
    ratio = np.tan(np.pi * f / fs) / math.tan(math.pi * fc / fs)
    with np.errstate(over="ignore"):  # at Nyquist tan is ~1e16: the power overflows to inf, gain 0
        gain = 1.0 / np.sqrt(1.0 + ratio ** (2 * n))
    if f.ndim == 0:
        return float(gain)
    return np.asarray(gain, dtype=np.float64)


class LowPassFilter:
    """Causal Butterworth low-pass applied to each action dim independently, one control step at a time.

    ``cutoff_hz`` defaults to the paper's 2 Hz; ``sample_hz`` is the control rate, which the filter
    cannot guess.  Call the filter (or :meth:`filter`) once per control step with the raw action
    ``[action_dim]``; it returns the filtered action as a new float32 array.  The state is float64,
    ``[n_sections, 2, action_dim]``, and the arithmetic is ``scipy.signal.sosfilt``'s.

    **Reset.**  :meth:`reset` with no argument sets the state to zero: the filter behaves as if the
    command had been 0 forever, so after a reset the filtered command ramps up from 0 toward the
    policy's action with the filter's step response (overshoot included for order >= 2), which is
    what a filtered command starting from rest physically does.  Call it at every episode start,
    as the paper's baseline does.  If "at rest" is not 0 for your robot (an asymmetric action range,
    a home pose), ``reset(initial=x)`` starts at the steady state of a constant input ``x``: feeding
    ``x`` then returns ``x`` from the first step on, and other inputs move away from ``x`` smoothly.

    Raises ValueError naming the field for a bad ``action_dim``, rates or order (see
    :func:`butterworth_sos`), and for actions of the wrong shape or with NaN/inf.
    """

    __slots__ = ("_action_dim", "_cutoff_hz", "_dc", "_order", "_sample_hz", "_sos", "_state")

    def __init__(self, action_dim: int, *, cutoff_hz: float = 2.0, sample_hz: float, order: int = 2) -> None:
        if isinstance(action_dim, bool) or not isinstance(action_dim, int | np.integer) or action_dim < 1:
            raise ValueError(f"action_dim must be a positive integer, got {action_dim!r}.")
        sos = butterworth_sos(order, cutoff_hz, sample_hz)
        sos.flags.writeable = False
        self._sos = sos
        self._action_dim = int(action_dim)
        self._cutoff_hz = float(cutoff_hz)
        self._sample_hz = float(sample_hz)
        self._order = int(order)
        # DC gain of each section (sum b / sum a): the steady state of a constant input, section by section.
        self._dc = sos[:, :3].sum(axis=1) / sos[:, 3:].sum(axis=1)
        self._state = np.zeros((sos.shape[0], 2, self._action_dim), dtype=np.float64)

    def _check_action(self, name: str, x: np.ndarray) -> np.ndarray:
        arr = np.asarray(x)
        if arr.dtype == np.bool_ or not np.issubdtype(arr.dtype, np.number):
            raise ValueError(f"{name} must be a numeric array, got dtype {arr.dtype}.")
        arr = arr.astype(np.float64)
        if arr.shape != (self._action_dim,):
            raise ValueError(f"{name} must have shape ({self._action_dim},), got {arr.shape}.")
        if not np.isfinite(arr).all():
            raise ValueError(f"{name} contains NaN or inf.")
        return arr

    def reset(self, initial: np.ndarray | None = None) -> None:
        """Zero the state (command at rest at 0), or start at the steady state of a constant ``initial``.

        With ``initial`` the state is what the filter would hold after an infinitely long constant
        input ``initial`` (scipy's ``sosfilt_zi`` scaled by it), so the next output for input
        ``initial`` is ``initial`` itself.
        """
        self._state = np.zeros_like(self._state)
        if initial is None:
            return
        u = self._check_action("initial", initial)
        for i, (b0, _b1, b2, _a0, _a1, a2) in enumerate(self._sos):
            y = self._dc[i] * u
            # Direct form II transposed at rest: y = b0 u + s0, s0 = b1 u - a1 y + s1, s1 = b2 u - a2 y.
            self._state[i, 1] = b2 * u - a2 * y
            self._state[i, 0] = y - b0 * u
            u = y

    def filter(self, x: np.ndarray) -> np.ndarray:
        """Filter one action ``[action_dim]`` (env units) and return the filtered one as new float32."""
        u = self._check_action("action", x)
        state = self._state
        for i, (b0, b1, b2, _a0, a1, a2) in enumerate(self._sos):
            s = state[i]
            y = b0 * u + s[0]
            s[0] = b1 * u - a1 * y + s[1]
            s[1] = b2 * u - a2 * y
            u = y
        return u.astype(np.float32)

    __call__ = filter

    @property
    def sos(self) -> np.ndarray:
        """The filter's second-order sections (float64, read-only), as :func:`butterworth_sos`."""
        return self._sos

    @property
    def state(self) -> np.ndarray:
        """A read-only copy of the filter state ``[n_sections, 2, action_dim]`` (float64)."""
        out = self._state.copy()
        out.flags.writeable = False
        return out

    @property
    def action_dim(self) -> int:
        """Number of action dims filtered."""
        return self._action_dim

    @property
    def cutoff_hz(self) -> float:
        """The -3 dB frequency in Hz."""
        return self._cutoff_hz

    @property
    def sample_hz(self) -> float:
        """The control (sampling) rate in Hz."""
        return self._sample_hz

    @property
    def order(self) -> int:
        """The Butterworth order."""
        return self._order

    def gain(self, freq_hz: float) -> float:
        """:func:`butterworth_gain` of this filter at ``freq_hz``."""
        return butterworth_gain(
            float(freq_hz), order=self._order, cutoff_hz=self._cutoff_hz, sample_hz=self._sample_hz
        )

    def __repr__(self) -> str:
        return (
            f"LowPassFilter(action_dim={self._action_dim}, cutoff_hz={self._cutoff_hz}, "
            f"sample_hz={self._sample_hz}, order={self._order})"
        )
