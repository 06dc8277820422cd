"""Robustness of a PI/PID loop with the exact dead time: Ms, gain, phase and delay margins.

L(jω) = C(jω)G(jω) with C(s) = Kc(1 + 1/(Ti s) + Td s/(1 + Td s/N)) and the exact e^{-jωd}
(:func:`engine.models.frequency_response`). python-control cannot represent an exact delay in
continuous time (its margin tools are used in the tests, on d = 0 loops), so the margins are
computed here (:class:`_FrequencyAnalysis`): |L| and the phase of the rational part are smooth
and a coarse log grid resolves them; the delay only subtracts ωd from the phase, so the
crossings of the negative real axis are where the unwrapped phase passes an odd multiple of −π,
found interval by interval and refined with ``brentq``, however fast the delay turns; gain
crossovers by ``brentq`` on log|L|; the peak of |S| = 1/|1 + L| on a dense grid (fine enough for
the delay's rotation) refined with ``minimize_scalar``, plus a local search next to each
high-frequency crossing. Definitions (Åström & Hägglund 2006, section 4.8): Ms = max|S|,
GM = 1/|L(jω180)| (the smallest over the crossings), PM = 180° + ∠L(jωc) (the smallest over
the gain crossovers), delay margin DM = min over gain crossovers of PM/ωc.
:func:`batch_maximum_sensitivity` gives Ms of many controllers with one vectorised sweep.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from engine.controller import PIDSettings
from engine.loop import loop_stable
from engine.models import DelayedModel, frequency_response
from engine.tuning.response import loop_grid, model_time_scales, sampled_loop

# scipy is imported inside the functions that use it (see engine.loop).
FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


def controller_frequency_response(settings: PIDSettings, omega: FloatArray) -> ComplexArray:
    """C(jω) = Kc(1 + 1/(jω Ti) + jω Td/(1 + jω Td/N)) of the continuous ideal PID."""
    s = 1j * np.asarray(omega, dtype=float)
    response = np.ones_like(s)
    if settings.Ti is not None:
        response = response + 1.0 / (settings.Ti * s)
    if settings.Td > 0.0:
        response = response + settings.Td * s / (1.0 + settings.Td * s / settings.N)
    return np.asarray(settings.Kc * response)


def loop_frequency_response(
    model: DelayedModel, settings: PIDSettings, omega: FloatArray
) -> ComplexArray:
    """L(jω) = C(jω)G(jω) with the exact e^{-jωd}."""
    return np.asarray(
        controller_frequency_response(settings, omega) * frequency_response(model, omega)
    )


@dataclass(frozen=True)
class Robustness:
    """Robustness figures of a stable continuous loop.

    Attributes:
        Ms: maximum sensitivity max|1/(1 + L(jω))|.
        omega_Ms: frequency of that peak, rad/s.
        GM: gain margin (ratio); None when L never crosses the negative real axis (unbounded).
        omega_180: phase-crossover frequency of GM, rad/s.
        PM_deg: phase margin in degrees; None when |L| never crosses 1.
        omega_c: gain-crossover frequency of PM, rad/s.
        DM: delay margin in seconds: the extra dead time that destabilises the loop.
        gain_crossovers: every gain crossover found, rad/s.
    """

    Ms: float
    omega_Ms: float
    GM: float | None
    omega_180: float | None
    PM_deg: float | None
    omega_c: float | None
    DM: float | None
    gain_crossovers: tuple[float, ...] = field(default_factory=tuple)


#: Where |L| is below this, |S| is within 2 % of 1 and the gain margin exceeds 50.
NEGLIGIBLE_LOOP_GAIN = 0.02
#: Coarse log-grid spacing (Δlnω) for the delay-free parts: |L| and the rational phase.
COARSE_STEP = 0.01
#: Beyond the last frequency with |L| ≥ this, |S| ≤ 1/(1 − 0.3) and its local maxima sit at the
#: crossings of the negative real axis, which are refined individually.
DENSE_LOOP_GAIN = 0.3
#: Crossings of the negative real axis refined, largest |L| first (GM and high-frequency Ms).
CROSSING_CANDIDATES = 3
#: Largest dense grid for Ms.
MAX_DENSE_POINTS = 20_000


class _ScalarLoop:
    """L(jω) at one frequency, by Horner's rule on precomputed coefficients (fast in Python).

    Used inside the root finders, which call it one point at a time.
    """

    def __init__(self, model: DelayedModel, settings: PIDSettings) -> None:
        num, den = model.rational()
        self.num = [complex(v) for v in num]
        self.den = [complex(v) for v in den]
        self.delay = model.dead_time
        self.settings = settings

    def rational(self, omega: float) -> complex:
        """C(jω)·N(jω)/D(jω), the loop without its delay."""
        s = 1j * omega
        numerator = 0j
        for coefficient in self.num:
            numerator = numerator * s + coefficient
        denominator = 0j
        for coefficient in self.den:
            denominator = denominator * s + coefficient
        settings = self.settings
        controller = 1.0 + 0j
        if settings.Ti is not None:
            controller += 1.0 / (settings.Ti * s)
        if settings.Td > 0.0:
            controller += settings.Td * s / (1.0 + settings.Td * s / settings.N)
        return settings.Kc * controller * numerator / denominator

    def __call__(self, log_omega: float) -> complex:
        omega = math.exp(log_omega)
        delay = complex(math.cos(omega * self.delay), -math.sin(omega * self.delay))
        return self.rational(omega) * delay


class _FrequencyAnalysis:
    """The loop's frequency response organised for margins and Ms with the exact delay.

    |L| and the phase of the rational part are smooth, so a coarse log grid resolves them; the
    delay only adds −ωd to the phase. Crossings of the negative real axis are then the points where
    the total unwrapped phase P(ω) = φ_rational(ω) − ωd passes an odd multiple of −π, found
    interval by interval on the coarse grid and refined by brentq, however fast the delay turns.
    """

    def __init__(self, model: DelayedModel, settings: PIDSettings) -> None:
        self.model = model
        self.settings = settings
        self.delay = model.dead_time
        fastest, total = model_time_scales(model)
        slowest = max(total, settings.Ti or 0.0)
        quickest = min(fastest, settings.Td / settings.N if settings.Td > 0.0 else math.inf)
        self.low, self.high = 1e-3 / slowest, 100.0 / quickest
        self.log_w = np.arange(math.log(self.low), math.log(self.high) + COARSE_STEP, COARSE_STEP)
        self.w = np.exp(self.log_w)
        num, den = model.rational()
        s = 1j * self.w
        rational = (
            controller_frequency_response(settings, self.w)
            * np.polyval(num, s)
            / np.polyval(den, s)
        )
        self.magnitude = np.abs(rational)
        self.rational_phase = np.unwrap(np.angle(rational))
        self.phase = self.rational_phase - self.w * self.delay
        self.scalar = _ScalarLoop(model, settings)

    def phase_at(self, log_omega: float, index: int) -> float:
        """Unwrapped total phase at ``log_omega``, on the branch of coarse grid point ``index``."""
        omega = math.exp(log_omega)
        angle = math.atan2(*reversed(_pair(self.scalar.rational(omega))))
        reference = float(self.rational_phase[index])
        branch = angle + 2.0 * math.pi * round((reference - angle) / (2.0 * math.pi))
        return branch - omega * self.delay

    def gain_crossovers(self) -> list[float]:
        """log ω of every gain crossover |L| = 1."""
        with np.errstate(divide="ignore"):
            log_magnitude = np.log(self.magnitude)
        brackets = np.nonzero(np.sign(log_magnitude[:-1]) != np.sign(log_magnitude[1:]))[0]
        return [
            _root(
                lambda x: math.log(abs(self.scalar.rational(math.exp(x)))),
                self.log_w[k],
                self.log_w[k + 1],
            )
            for k in brackets
        ]

    def negative_real_crossings(self) -> list[float]:
        """log ω of the crossings of the negative real axis with the largest |L|."""
        levels_low = np.floor((self.phase[:-1] + math.pi) / (2.0 * math.pi))
        levels_high = np.floor((self.phase[1:] + math.pi) / (2.0 * math.pi))
        intervals = np.nonzero(levels_low != levels_high)[0]
        if intervals.size == 0:
            return []
        size = np.maximum(self.magnitude[intervals], self.magnitude[intervals + 1])
        chosen = intervals[np.argsort(-size)[:CROSSING_CANDIDATES]]
        crossings: list[float] = []
        for k in chosen:
            upper = max(levels_low[k], levels_high[k])
            # the crossed level −π + 2π·j, one per interval (the coarse step keeps the rational
            # phase slow; the delay part may pass several levels, the one nearest the start is
            # taken, the others have smaller |L| only at higher ω within the same interval)
            level = -math.pi + 2.0 * math.pi * float(upper)
            low, high = float(self.log_w[k]), float(self.log_w[k + 1])
            index = int(k)

            def offset(x: float, index: int = index, level: float = level) -> float:
                return self.phase_at(x, index) - level

            if offset(low) * offset(high) > 0.0:
                continue
            crossings.append(_root(offset, low, high))
        return crossings

    def dense_grid(self) -> FloatArray:
        """Log ω grid over the band where |S| can peak, fine enough for the delay's rotation.

        It runs to the last frequency with |L| ≥ 0.02 (beyond, |S| is within 2 % of 1), but
        stops earlier, at the larger of the last |L| ≥ 0.3 and ω = 60/d: past that the delay turns
        L once round while |L| changes by under 10 %, so each local peak of |S| sits next to a
        crossing of the negative real axis and is refined there instead.
        """
        top = self._last_frequency(NEGLIGIBLE_LOOP_GAIN)
        if self.delay > 0.0:
            top = min(top, max(self._last_frequency(DENSE_LOOP_GAIN), 60.0 / self.delay))
        top = min(max(top, 10.0 * self.low), self.high)
        step = COARSE_STEP
        if self.delay > 0.0:
            step = min(step, 0.25 / (top * self.delay))
        count = int(min(max(math.log(top / self.low) / step, 400), MAX_DENSE_POINTS))
        return np.linspace(math.log(self.low), math.log(top), count)

    def _last_frequency(self, level: float) -> float:
        """1.2 times the highest coarse-grid frequency where |L| ≥ ``level``."""
        significant = np.nonzero(self.magnitude >= level)[0]
        return float(self.w[significant[-1]]) * 1.2 if significant.size else 10.0 * self.low

    def maximum_sensitivity(self, crossings: Sequence[float]) -> tuple[float, float]:
        """(Ms, ω at Ms): the dense-grid peak, and the peaks next to the given crossings."""
        from scipy import optimize

        log_w = self.dense_grid()
        w = np.exp(log_w)
        sensitivity = 1.0 / np.abs(1.0 + loop_frequency_response(self.model, self.settings, w))

        def value(x: float) -> float:
            return 1.0 / abs(1.0 + self.scalar(x))

        best, omega_best = _refined_peak(log_w, sensitivity, value)
        best_x = math.log(omega_best)
        for x in crossings:
            if x <= log_w[-1]:
                continue
            omega = math.exp(x)
            # |S| peaks within a quarter turn of the delay's phase from the crossing
            half_width = min(0.5 * math.pi / (omega * self.delay), 0.5) if self.delay else 0.5
            result = optimize.minimize_scalar(
                lambda y: -value(y),
                bounds=(x - half_width, x + half_width),
                method="bounded",
                options={"xatol": 1e-10},
            )
            candidate = max(-float(result.fun), value(x))
            if candidate > best:
                best, best_x = candidate, float(result.x)
        return best, math.exp(best_x)


def _pair(value: complex) -> tuple[float, float]:
    return value.real, value.imag


def robustness(model: DelayedModel, settings: PIDSettings) -> Robustness:
    """Ms, GM, PM and DM of the continuous loop with the exact delay (module docstring).

    The caller must know the loop is stable (:func:`loop_stable`); for an unstable loop
    these numbers have no meaning.
    """
    analysis = _FrequencyAnalysis(model, settings)
    loop_at = analysis.scalar
    crossovers = analysis.gain_crossovers()
    pm_deg: float | None = None
    omega_c: float | None = None
    dm: float | None = None
    for x in crossovers:
        margin = math.degrees(float(np.angle(-loop_at(x))))
        omega_value = math.exp(x)
        delay_margin = math.radians(margin % 360.0) / omega_value
        if pm_deg is None or margin < pm_deg:
            pm_deg, omega_c = margin, omega_value
        if dm is None or delay_margin < dm:
            dm = delay_margin
    crossings = analysis.negative_real_crossings()
    gm: float | None = None
    omega_180: float | None = None
    for x in crossings:
        margin = 1.0 / abs(loop_at(x))
        if gm is None or margin < gm:
            gm, omega_180 = margin, math.exp(x)
    ms, omega_ms = analysis.maximum_sensitivity(crossings)
    return Robustness(
        Ms=ms,
        omega_Ms=omega_ms,
        GM=gm,
        omega_180=omega_180,
        PM_deg=pm_deg,
        omega_c=omega_c,
        DM=dm,
        gain_crossovers=tuple(math.exp(x) for x in crossovers),
    )


def maximum_sensitivity(model: DelayedModel, settings: PIDSettings) -> float:
    """Ms alone (the optimiser's constraint); inf when the sampled loop is unstable."""
    grid = loop_grid(model)
    loop = sampled_loop(model, settings, grid.sample_period)
    if not loop_stable(loop.characteristic):
        return math.inf
    return _scalar_maximum_sensitivity(model, settings)


def _root(function: Callable[[float], float], low: float, high: float) -> float:
    """brentq on a bracket from the grid (the sign change is already known)."""
    from scipy import optimize

    return float(optimize.brentq(function, low, high, xtol=1e-13, rtol=1e-13))


def _refined_peak(
    log_w: FloatArray, values: FloatArray, function: Callable[[float], float]
) -> tuple[float, float]:
    """Largest local maximum of ``values`` on the grid, refined by bounded Brent search.

    The three highest local maxima of the grid are refined so that a narrow peak between grid
    points that is the true maximum is not lost to a broad one.
    """
    from scipy import optimize

    k_max = int(np.argmax(values))
    interior = np.nonzero((values[1:-1] >= values[:-2]) & (values[1:-1] >= values[2:]))[0] + 1
    candidates = sorted(set(interior.tolist()) | {k_max}, key=lambda k: -values[k])[:3]
    best_value, best_x = float(values[k_max]), float(log_w[k_max])
    for k in candidates:
        if k == 0 or k == values.size - 1:
            continue
        result = optimize.minimize_scalar(
            lambda x: -function(x),
            bounds=(float(log_w[k - 1]), float(log_w[k + 1])),
            method="bounded",
            options={"xatol": 1e-10},
        )
        if -float(result.fun) > best_value:
            best_value, best_x = -float(result.fun), float(result.x)
    return best_value, math.exp(best_x)


#: Golden-section steps of the batched Ms refinement: a bracket of two grid steps (≤ 0.02 in
#: ln ω) shrinks by 0.618 per step, to below the 1e-10 xatol of the scalar search.
GOLDEN_ITERATIONS = 42
#: Allowance for |L| growing between coarse grid points when |S| is bounded above the dense band.
BOUND_ALLOWANCE = 1.05


@dataclass(frozen=True)
class _ControllerBatch:
    """The continuous ideal PIDs C_i(jω) of many settings, as arrays (one entry per row)."""

    kc: FloatArray
    inv_ti: FloatArray
    td: FloatArray
    n: FloatArray

    @classmethod
    def of(cls, settings: Sequence[PIDSettings]) -> _ControllerBatch:
        return cls(
            kc=np.array([s.Kc for s in settings], dtype=float),
            inv_ti=np.array([0.0 if s.Ti is None else 1.0 / s.Ti for s in settings]),
            td=np.array([s.Td for s in settings], dtype=float),
            n=np.array([s.N for s in settings], dtype=float),
        )

    def response(self, omega: FloatArray, rows: NDArray[np.intp] | None = None) -> ComplexArray:
        """C(jω): an (rows, W) array for a common grid ``omega`` of shape (W,), or one value
        per entry when ``rows`` gives the row of each entry of ``omega``."""
        if rows is None:
            kc, inv_ti, td, n = (v[:, None] for v in (self.kc, self.inv_ti, self.td, self.n))
        else:
            kc, inv_ti, td, n = self.kc[rows], self.inv_ti[rows], self.td[rows], self.n[rows]
        s = 1j * np.asarray(omega, dtype=float)
        return np.asarray(kc * (1.0 + inv_ti / s + td * s / (1.0 + td * s / n)))


def _dense_frequency_grid(low: float, top: float, delay: float) -> FloatArray:
    """ln ω from ``low`` to ``top``: steps of 0.01, and no more than 0.25 rad of delay phase.

    The same resolution as :meth:`_FrequencyAnalysis.dense_grid` at its top, everywhere: below
    ω = 25/d a log step of 0.01 is finer than 0.25 rad of ωd; above it, ω is spaced linearly by
    0.25/d, which keeps the delay's rotation per step at 0.25 rad with far fewer points than a
    log grid of that step over the whole band.
    """
    split = 25.0 / delay if delay > 0.0 else math.inf
    count = max(math.ceil(math.log(min(split, top) / low) / COARSE_STEP), 400)
    grid = np.linspace(math.log(low), math.log(min(split, top)), count + 1)
    if top > split:
        linear = np.arange(split, top + 0.25 / delay, 0.25 / delay)[1:]
        grid = np.concatenate((grid, np.log(linear)))
    return grid


def _golden_maximum(
    function: Callable[[FloatArray], FloatArray], low: FloatArray, high: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Element-wise golden-section search for the maximum of ``function`` in [low, high]."""
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = low.copy(), high.copy()
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = function(c), function(d)
    for _ in range(GOLDEN_ITERATIONS):
        left = fc >= fd  # the maximum is in [a, d]
        a, b = np.where(left, a, c), np.where(left, d, b)
        new_c = np.where(left, b - ratio * (b - a), d)
        new_d = np.where(left, c, a + ratio * (b - a))
        probe = np.where(left, new_c, new_d)
        value = function(probe)
        fc, fd = np.where(left, value, fd), np.where(left, fc, value)
        c, d = new_c, new_d
    better = fc >= fd
    return np.where(better, fc, fd), np.where(better, c, d)


def batch_maximum_sensitivity(model: DelayedModel, settings: Sequence[PIDSettings]) -> FloatArray:
    """Ms of every controller in ``settings`` around ``model``, vectorised over the controllers.

    The same figure as :func:`maximum_sensitivity` (to about 1e-9; tests/unit/test_evaluation.py)
    computed for all controllers on one frequency grid: a coarse log grid (step 0.01) of
    |L| = |C·N/D| sets the band where |S| can peak (as :meth:`_FrequencyAnalysis.dense_grid`:
    up to where |L| ≥ 0.02, but not beyond the larger of the last |L| ≥ 0.3 and 60/d), |S| on
    :func:`_dense_frequency_grid` over the widest such band, and the three highest local maxima
    of each row refined by a vectorised golden-section search. Above the band |L| < 0.3 and
    |S| ≤ 1/(1 − |L|); a controller whose bound there exceeds its peak (a robust loop with a
    slowly falling high-frequency gain) is recomputed by the scalar method, so the result is
    never below what :func:`maximum_sensitivity` finds.

    The caller must know each loop is stable (:func:`loop_stable`).
    """
    rows = len(settings)
    if rows == 0:
        return np.zeros(0)
    controllers = _ControllerBatch.of(settings)
    fastest, total = model_time_scales(model)
    delay = model.dead_time
    slowest = max([total, *(s.Ti for s in settings if s.Ti is not None)])
    filters = [s.Td / s.N for s in settings if s.Td > 0.0]
    low, high = 1e-3 / slowest, 100.0 / min([fastest, *filters])
    log_w = np.arange(math.log(low), math.log(high) + COARSE_STEP, COARSE_STEP)
    w = np.exp(log_w)
    num, den = model.rational()
    plant_rational = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    magnitude = np.abs(controllers.response(w) * plant_rational)

    def last_frequency(level: float) -> FloatArray:
        above = magnitude >= level
        index = w.size - 1 - np.argmax(above[:, ::-1], axis=1)
        return np.where(above.any(axis=1), w[index] * 1.2, 10.0 * low)

    top = last_frequency(NEGLIGIBLE_LOOP_GAIN)
    if delay > 0.0:
        top = np.minimum(top, np.maximum(last_frequency(DENSE_LOOP_GAIN), 60.0 / delay))
    band_top = float(np.clip(np.max(top), 10.0 * low, high))
    if delay > 0.0 and 4.0 * band_top * delay > MAX_DENSE_POINTS:
        # Past 25/d the grid steps 0.25/d (the delay's rotation): a band this wide (a lag far
        # faster than the delay, d/τ ≫ 1, e.g. τ typed in s for ms) would need more points
        # than any one loop's grid may have, and memory for all rows at once (τ = 1e-9 with
        # d = 0.5 asked for 74 GiB). The scalar method bounds its grid and refines at the
        # crossings, so each controller gets the figure :func:`maximum_sensitivity` gives.
        return np.array([_scalar_maximum_sensitivity(model, s) for s in settings])
    dense = _dense_frequency_grid(low, band_top, delay)
    dense_w = np.exp(dense)
    sensitivity = 1.0 / np.abs(
        1.0 + controllers.response(dense_w) * frequency_response(model, dense_w)
    )
    # the three highest interior local maxima of each row, refined between their neighbours
    interior = sensitivity[:, 1:-1]
    local = (interior >= sensitivity[:, :-2]) & (interior >= sensitivity[:, 2:])
    candidates = np.where(local, interior, -np.inf)
    picks = np.argsort(-candidates, axis=1)[:, :3]
    picked = np.take_along_axis(candidates, picks, axis=1)
    row_index = np.repeat(np.arange(rows), picks.shape[1])
    centre = picks.ravel() + 1
    lower, upper = dense[centre - 1], dense[centre + 1]

    def value(x: FloatArray) -> FloatArray:
        omega = np.exp(x)
        loop = controllers.response(omega, row_index) * frequency_response(model, omega)
        return np.asarray(1.0 / np.abs(1.0 + loop))

    refined, _ = _golden_maximum(value, lower, upper)
    refined = np.where(np.isfinite(picked.ravel()), refined, -np.inf).reshape(picks.shape)
    peak = np.maximum(np.max(sensitivity, axis=1), np.max(refined, axis=1))
    beyond = w > dense_w[-1]
    if np.any(beyond):
        largest = np.minimum(BOUND_ALLOWANCE * np.max(magnitude[:, beyond], axis=1), 1.0 - 1e-12)
        for index in np.nonzero(1.0 / (1.0 - largest) > peak)[0]:
            exact = _scalar_maximum_sensitivity(model, settings[int(index)])
            peak[index] = max(float(peak[index]), exact)
    return np.asarray(peak)


def _scalar_maximum_sensitivity(model: DelayedModel, settings: PIDSettings) -> float:
    """Ms of one stable loop by :class:`_FrequencyAnalysis` (its bounded grid, refined at the
    crossings of the negative real axis)."""
    analysis = _FrequencyAnalysis(model, settings)
    return analysis.maximum_sensitivity(analysis.negative_real_crossings())[0]
