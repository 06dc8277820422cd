"""The tuning loop's IIR filter (engine.loop.recursive_filter) and its state space without
scipy.signal, against scipy.signal itself.

Reference: ``scipy.signal.lfilter`` and ``scipy.signal.tf2ss``, the functions they replace on
the ``tdid tune`` path. Both compute the same recursion in another order (lfilter's transposed
direct form against LAPACK's forward substitution), so they agree to rounding: the tolerance,
1e-12 of the response's size, is a thousand times the worst difference measured on these
filters (4e-14 relative) and far below any figure the metrics print.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from engine.controller import PIDSettings
from engine.loop import FILTER_BLOCK, MAX_BANDED_ORDER, continuous_loop, recursive_filter
from engine.models import FOPDT, SOPDT
from engine.simulation import controller_canonical_form


def _sparse_loop_characteristic(delay: int) -> np.ndarray:
    """A stable P(q) shaped like a loop's: a short A·Dc and a few delayed feedback terms."""
    p = np.zeros(delay + 3)
    p[:3] = [1.0, -1.9, 0.905]
    p[delay], p[delay + 1] = 0.002, 0.001
    return p


@pytest.mark.parametrize(
    ("delay", "samples"),
    [
        (1, 4000),
        (3, 3 * FILTER_BLOCK + 17),  # across block boundaries, the short tail block too
        (50, 4000),
        (100, 2 * FILTER_BLOCK + 1),
        (300, 4000),
        (MAX_BANDED_ORDER + 10, 3000),  # past the banded orders: lfilter itself
    ],
)
def test_sparse_loop_filter_matches_lfilter(delay: int, samples: int) -> None:
    p = _sparse_loop_characteristic(delay)
    b = np.zeros(delay + 2)
    b[delay], b[delay + 1] = 0.01, 0.005
    values = np.random.default_rng(delay).standard_normal(samples)
    reference = signal.lfilter(b, p, values)
    ours = recursive_filter(b, p, values)
    assert np.max(np.abs(ours - reference)) <= 1e-12 * np.max(np.abs(reference))


@pytest.mark.parametrize(("delay", "done"), [(50, 2000), (50, 20), (3, FILTER_BLOCK + 5)])
def test_a_continued_filter_equals_one_filter_over_all(delay: int, done: int) -> None:
    """A horizon extended from the outputs already filtered (``known``), as lfilter's ``zi``
    did: the same as filtering all samples at once, also when fewer samples are known than the
    filter's order (20 < 53) and when the known part ends inside a block."""
    p = _sparse_loop_characteristic(delay)
    b = np.zeros(delay + 2)
    b[delay], b[delay + 1] = 0.01, 0.005
    step = np.ones(3 * FILTER_BLOCK)
    reference = signal.lfilter(b, p, step)
    continued = recursive_filter(b, p, step, known=recursive_filter(b, p, step[:done]))
    assert np.max(np.abs(continued - reference)) <= 1e-12 * np.max(np.abs(reference))


def test_a_long_response_solves_in_bounded_memory() -> None:
    """The longest tuning horizon (20 000 samples doubled to 16 times) at the most samples per
    dead time (100): one band over all of it would be 107 × 320 000 doubles, 274 MB; solved in
    blocks it is 107 × FILTER_BLOCK (7 MB). Bound 40 MB: the band plus the few arrays of the
    response's own length (2.6 MB each)."""
    import tracemalloc

    p = _sparse_loop_characteristic(104)
    b = np.zeros(106)
    b[104] = 0.01
    step = np.ones(320_000)
    tracemalloc.start()
    try:
        recursive_filter(b, p, step)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 40e6


def test_leading_coefficient_and_trailing_zeros_are_normalised() -> None:
    rng = np.random.default_rng(7)
    x = rng.standard_normal(500)
    b = np.array([0.5, 0.2, -0.1])
    a = np.array([2.0, -1.2, 0.3, 0.0, 0.0])
    reference = signal.lfilter(b, a, x)
    assert np.allclose(recursive_filter(b, a, x), reference, rtol=0.0, atol=1e-12)


def test_pure_fir_and_empty_input() -> None:
    x = np.arange(10.0)
    assert np.allclose(
        recursive_filter(np.array([1.0, 1.0]), np.array([1.0]), x),
        signal.lfilter([1.0, 1.0], [1.0], x),
        rtol=0.0,
        atol=1e-12,
    )
    assert recursive_filter(np.array([1.0]), np.array([1.0, -0.5]), np.zeros(0)).size == 0


def test_zero_leading_denominator_is_refused() -> None:
    with pytest.raises(ValueError, match="leading denominator"):
        recursive_filter(np.array([1.0]), np.array([0.0, 1.0]), np.ones(3))


def _long_double_step_response(
    forcing: np.ndarray, characteristic: np.ndarray, n: int
) -> np.ndarray:
    """w = (forcing/P)·step by the plain recursion in extended precision (x87 long double)."""
    p = characteristic.astype(np.longdouble)
    driven = np.cumsum(np.concatenate((forcing, np.zeros(max(n - forcing.size, 0)))))[:n]
    w = np.zeros(n, dtype=np.longdouble)
    lags = np.flatnonzero(p[1:]) + 1
    for k in range(n):
        past = lags[lags <= k]
        w[k] = (driven[k] - np.sum(p[past] * w[k - past])) / p[0]
    return w


def test_a_real_tuning_loop_is_as_accurate_as_lfilter() -> None:
    """The PID loop around a SOPDT with a fractional delay: the filter tdid tune runs.

    w = (B/P)·step grows to ~1e7 here (P(1) is O(h²)) and y = Dc·w cancels it, so both filters
    lose digits; against an extended-precision recursion the responses are off by 1.9e-10
    (ours) and 4.4e-10 (lfilter), measured. The bound, 1e-9 of the response, is w's size times
    the double epsilon: what any double-precision recursion can promise.
    """
    model = SOPDT(K=2.0, tau1=3.0, tau2=1.0, d=0.73)
    loop = continuous_loop(model, PIDSettings(Kc=0.8, Ti=3.5, Td=0.6), 0.0146)
    samples = 3000
    ours = loop.response(loop.forcing, samples)
    exact = _long_double_step_response(loop.forcing, loop.characteristic, samples)
    reference = signal.lfilter(loop.forcing, loop.characteristic, np.ones(samples))
    for taps in (loop.setpoint_filter, loop.load_filter):
        y_exact = np.convolve(taps.astype(np.longdouble), exact)[:samples]
        scale = float(np.max(np.abs(y_exact)))
        error_ours = float(np.max(np.abs(np.convolve(taps, ours)[:samples] - y_exact)))
        error_lfilter = float(np.max(np.abs(np.convolve(taps, reference)[:samples] - y_exact)))
        assert error_ours <= 1e-9 * scale
        assert error_ours <= 2.0 * error_lfilter


@pytest.mark.parametrize(
    ("num", "den"),
    [
        ([1.0], [1.0, 1.0]),
        ([2.0], [3.0, 4.0, 1.0]),
        ([0.0, 0.5, 1.0], [1.0, 0.7, 0.2]),
        ([1.0, 0.0, 0.0], [2.0, 1.0, 0.5]),
        ([4.0], [2.0]),
    ],
)
@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")  # tf2ss on a leading 0
def test_state_space_is_tf2ss_realisation(num: list[float], den: list[float]) -> None:
    a_ref, b_ref, c_ref, d_ref = signal.tf2ss(num, den)
    a_mat, b_vec, c_vec, d_term = controller_canonical_form(np.array(num), np.array(den))
    assert np.array_equal(a_mat, a_ref)
    assert np.array_equal(b_vec, b_ref[:, 0])
    assert np.allclose(c_vec, c_ref[0], rtol=0.0, atol=1e-15)
    assert d_term == pytest.approx(float(d_ref[0, 0]), abs=1e-15)


def test_fopdt_loop_unchanged_by_realisation() -> None:
    """A FOPDT's rational part 1/(τs + 1): one state, the same as tf2ss gives."""
    num, den = FOPDT(K=1.5, tau=2.0, d=0.4).rational()
    a_ref, _, c_ref, _ = signal.tf2ss(num, den)
    a_mat, _, c_vec, _ = controller_canonical_form(num, den)
    assert np.array_equal(a_mat, a_ref) and np.allclose(c_vec, c_ref[0], atol=1e-15)
