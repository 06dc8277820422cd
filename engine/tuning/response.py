"""The closed loop of a PI/PID around a model, in time: step responses and their figures.

The loop is :func:`engine.loop.continuous_loop`: the continuous ideal PID around the model with
its exact dead time, sampled with an O(h²) error (only the delayed output is interpolated
between samples; the rest is discretised exactly), so the figures are those of the continuous
controller, like the margins of :mod:`engine.tuning.margins`.

Sample period and horizon (:func:`loop_grid`): h = (fastest time scale of the model)/50, where
the time scales are the dead time and the time constants of the poles, but at least d/100 (a
delay-dominant loop's time scale is d), then shortened so that d is a whole number of samples
(the delay's breakpoints fall on samples). h depends only on the model, so every suggestion
for one model and the optimum (:mod:`engine.tuning.optimum`) are simulated on the same grid. The
horizon starts at 10·(Σ time constants + d) (at most 20 000 samples; h grows if needed) and is
doubled, up to 16 times its start, until both responses have settled (the last tenth of the
record within 0.01 % of the step); a response that never settles is reported with a warning.
Error integrals use the trapezoidal rule on the samples (error O(h²), like the loop's).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from engine.controller import PIDSettings
from engine.errors import TuningError
from engine.loop import SampledLoop, continuous_loop, loop_stable, recursive_filter
from engine.models import DelayedModel, steady_state_gain

# scipy is imported inside the functions that use it (see engine.loop).
FloatArray = NDArray[np.float64]

#: Samples per fastest model time scale (see the module docstring).
SAMPLES_PER_FASTEST_SCALE = 50
#: At most this many samples per dead time: a delay-dominant loop's time scale is the delay, so
#: finer sampling of a faster lag buys nothing and would only lengthen the filters.
MAX_SAMPLES_PER_DELAY = 100
#: Most samples in the first horizon; h grows beyond fastest/50 rather than exceed it.
MAX_BASE_SAMPLES = 20_000
#: The horizon may be doubled until it is this many times its first value.
MAX_HORIZON_FACTOR = 16
#: A response has settled when its last tenth stays within this fraction of the step.
SETTLED_TOLERANCE = 1e-4
#: Settling band of the settling time (2 %).
SETTLING_BAND = 0.02

UNSTABLE_WARNING = "closed loop unstable"
#: The figures :func:`time_domain_metrics` reports (seconds for times, percent for overshoot).
TIME_DOMAIN_METRICS = (
    "IAE_setpoint",
    "ISE_setpoint",
    "ITAE_setpoint",
    "IAE_load",
    "ISE_load",
    "ITAE_load",
    "overshoot_percent",
    "rise_time",
    "settling_time",
    "settling_time_load",
    "peak_deviation_load",
    "peak_effort",
    "peak_effort_load",
    "offset_setpoint",
    "offset_load",
)


# --------------------------------------------------------------------------------------------
# Time scales and the simulation grid
# --------------------------------------------------------------------------------------------


def model_time_scales(model: DelayedModel) -> tuple[float, float]:
    """(fastest, total) time scale of ``model`` in seconds.

    The scales are the dead time (when > 0) and 1/|p| for every non-zero pole p of the rational
    part; ``total`` is their sum (the τ + d of a FOPDT). An integrating model with no other scale
    (IPDT with d = 0) has none, which is rejected.

    Raises:
        TuningError: the model has no time scale at all.
    """
    _, den = model.rational()
    poles = np.roots(den) if len(den) > 1 else np.zeros(0)
    scales = [1.0 / abs(p) for p in poles if abs(p) > 1e-12]
    if model.dead_time > 0.0:
        scales.append(model.dead_time)
    if not scales:
        raise TuningError(
            "the model has neither a dead time nor a time constant to judge a loop by"
        )
    return min(scales), float(sum(scales))


@dataclass(frozen=True)
class LoopGrid:
    """Sample period and first horizon of the closed-loop simulations of one model.

    Attributes:
        sample_period: h in seconds.
        samples: number of samples in the first horizon.
    """

    sample_period: float
    samples: int

    @property
    def horizon(self) -> float:
        """First horizon in seconds."""
        return self.sample_period * (self.samples - 1)


def loop_grid(model: DelayedModel) -> LoopGrid:
    """The sample period and first horizon for ``model`` (see the module docstring)."""
    return _loop_grid(cast(Any, model))


@lru_cache(maxsize=256)
def _loop_grid(model: Any) -> LoopGrid:
    fastest, total = model_time_scales(model)
    horizon = 10.0 * total
    h = max(
        fastest / SAMPLES_PER_FASTEST_SCALE,
        model.dead_time / MAX_SAMPLES_PER_DELAY,
        horizon / MAX_BASE_SAMPLES,
    )
    if model.dead_time > 0.0:
        h = model.dead_time / math.ceil(model.dead_time / h - 1e-9)
    return LoopGrid(sample_period=h, samples=math.ceil(horizon / h) + 1)


def final_values(model: DelayedModel, settings: PIDSettings) -> tuple[float, float]:
    """Steady-state output after a unit setpoint step and after a unit load step.

    From the continuous loop at s = 0 (the sampled loop has the same static gains), in closed
    form because P(1) of a sampled loop is O(h²) and summing its coefficients loses digits: with
    integral action (1, 0); otherwise, with G(0) = G0, u = Kc(b·r − y) gives
    (Kc·b·G0/(1 + Kc·G0), G0/(1 + Kc·G0)), and for an integrating plant (b, 1/Kc).
    """
    if settings.Ti is not None:
        return 1.0, 0.0
    g0 = steady_state_gain(model)
    kc = settings.Kc
    if math.isinf(g0):
        return settings.b, 1.0 / kc
    return kc * settings.b * g0 / (1.0 + kc * g0), g0 / (1.0 + kc * g0)


def sampled_loop(model: DelayedModel, settings: PIDSettings, h: float) -> SampledLoop:
    """The loop of the continuous ``settings`` around ``model`` on the grid h."""
    return continuous_loop(model, settings, h)


# --------------------------------------------------------------------------------------------
# Step-response figures
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StepResponses:
    """The setpoint and load step responses of a stable sampled loop.

    Attributes:
        t: sample times in seconds.
        y_setpoint: output after a unit setpoint step at t = 0.
        u_setpoint: controller output after that step.
        y_load: output after a unit load step at the plant input at t = 0.
        u_load: controller output after that load step.
        settled: both responses settled within the horizon.
    """

    t: FloatArray
    y_setpoint: FloatArray
    u_setpoint: FloatArray
    y_load: FloatArray
    u_load: FloatArray
    settled: bool


def _fir(taps: FloatArray, values: FloatArray) -> FloatArray:
    """``scipy.signal.lfilter(taps, [1.0], values)``, which computes exactly this convolution
    (scipy 1.17 ``_signaltools.lfilter``), without its per-call axis handling."""
    return np.convolve(taps, values)[: values.size]


def _tail_settled(values: FloatArray, final: float, scale: float) -> bool:
    tail = values[-max(values.size // 10, 2) :]
    return bool(np.max(np.abs(tail - final)) <= SETTLED_TOLERANCE * max(scale, 1e-300))


def step_responses(
    loop: SampledLoop,
    samples: int,
    finals: tuple[float, float],
    responses: Sequence[str] = ("setpoint", "load"),
) -> StepResponses:
    """Simulate the wanted unit-step responses, extending the horizon until they settle.

    One recursive filter gives w = (B/P)·step (see :class:`SampledLoop`); the horizon is
    doubled by continuing that filter from the samples already filtered, so an extension costs
    only the new samples.

    Args:
        loop: the sampled loop.
        samples: first horizon in samples.
        finals: steady-state outputs (setpoint, load) from :func:`final_values`.
        responses: which of ``setpoint`` and ``load`` to report.
    """
    count = samples
    w = np.zeros(0)
    while True:
        w = recursive_filter(loop.forcing, loop.characteristic, np.ones(count), known=w)
        settled = True
        if "setpoint" in responses:
            y_r = _fir(loop.setpoint_filter, w)
            settled &= _tail_settled(y_r, finals[0], 1.0)
        if "load" in responses:
            y_l = _fir(loop.load_filter, w)
            peak = float(np.max(np.abs(y_l)))
            settled &= _tail_settled(y_l, finals[1], peak)
        if settled or count >= samples * MAX_HORIZON_FACTOR:
            break
        count *= 2
    empty = np.zeros(0)
    ones, zeros = np.ones(count), np.zeros(count)
    if "setpoint" in responses:
        u_r = loop.controller_output(ones, y_r)
    else:
        y_r = u_r = empty
    if "load" in responses:
        u_l = loop.controller_output(zeros, y_l)
    else:
        y_l = u_l = empty
    t = np.arange(count, dtype=float) * loop.h
    return StepResponses(t, y_r, u_r, y_l, u_l, settled)


def _first_crossing(t: FloatArray, values: FloatArray, level: float) -> float | None:
    """First time ``values`` reaches ``level`` (rising), linearly interpolated."""
    above = np.nonzero(values >= level)[0]
    if above.size == 0:
        return None
    k = int(above[0])
    if k == 0:
        return float(t[0])
    v0, v1 = values[k - 1], values[k]
    return float(t[k - 1] + (level - v0) / (v1 - v0) * (t[k] - t[k - 1]))


def settling_time(t: FloatArray, values: FloatArray, final: float, band: float) -> float:
    """Time after which |values − final| stays within ``band``, interpolated between samples."""
    outside = np.nonzero(np.abs(values - final) > band)[0]
    if outside.size == 0:
        return 0.0
    k = int(outside[-1])
    if k + 1 >= values.size:
        return float(t[-1])
    # interpolate where the deviation meets the band between samples k and k+1
    d0 = abs(values[k] - final) - band
    d1 = abs(values[k + 1] - final) - band
    fraction = d0 / (d0 - d1) if d0 != d1 else 1.0
    return float(t[k] + fraction * (t[k + 1] - t[k]))


def _error_integrals(t: FloatArray, error: FloatArray) -> dict[str, float]:
    absolute = np.abs(error)
    return {
        "IAE": float(np.trapezoid(absolute, t)),
        "ISE": float(np.trapezoid(error * error, t)),
        "ITAE": float(np.trapezoid(t * absolute, t)),
    }


def time_domain_metrics(
    model: DelayedModel, settings: PIDSettings, grid: LoopGrid | None = None
) -> tuple[dict[str, float | None], list[str]]:
    """Setpoint- and load-step figures of the sampled loop.

    Returns:
        (metrics, warnings). Metrics are None where they do not exist: all of them for an
        unstable loop, the error integrals when the controller leaves a steady-state offset.
    """
    grid = grid or loop_grid(model)
    loop = sampled_loop(model, settings, grid.sample_period)
    metrics: dict[str, float | None] = dict.fromkeys(TIME_DOMAIN_METRICS)
    notes: list[str] = []
    if not loop_stable(loop.characteristic):
        return metrics, [UNSTABLE_WARNING]
    final_setpoint, final_load = final_values(model, settings)
    responses = step_responses(loop, grid.samples, (final_setpoint, final_load))
    t = responses.t
    offset_setpoint = 1.0 - final_setpoint
    metrics["offset_setpoint"] = offset_setpoint
    metrics["offset_load"] = 0.0 - final_load
    if offset_setpoint != 0.0:
        notes.append(
            f"no integral action: the setpoint error settles at {offset_setpoint:.3g}, so the "
            "setpoint error integrals are unbounded"
        )
    else:
        for key, value in _error_integrals(t, 1.0 - responses.y_setpoint).items():
            metrics[f"{key}_setpoint"] = value
    if final_load != 0.0:
        notes.append(
            f"no integral action: a unit load leaves an output offset of {final_load:.3g}, so the "
            "load error integrals are unbounded"
        )
    else:
        for key, value in _error_integrals(t, -responses.y_load).items():
            metrics[f"{key}_load"] = value
    y_r = responses.y_setpoint
    if abs(final_setpoint) > 1e-12:
        normalised = y_r / final_setpoint
        metrics["overshoot_percent"] = max(0.0, float(np.max(normalised) - 1.0) * 100.0)
        rise_start = _first_crossing(t, normalised, 0.1)
        rise_end = _first_crossing(t, normalised, 0.9)
        if rise_start is not None and rise_end is not None:
            metrics["rise_time"] = rise_end - rise_start
        metrics["settling_time"] = settling_time(
            t, y_r, final_setpoint, SETTLING_BAND * abs(final_setpoint)
        )
    peak_load = float(np.max(np.abs(responses.y_load)))
    metrics["peak_deviation_load"] = peak_load
    metrics["settling_time_load"] = settling_time(
        t, responses.y_load, final_load, SETTLING_BAND * peak_load
    )
    metrics["peak_effort"] = float(np.max(np.abs(responses.u_setpoint)))
    metrics["peak_effort_load"] = float(np.max(np.abs(responses.u_load)))
    if not responses.settled:
        notes.append(
            f"the responses had not settled after {t[-1]:.4g} s; the integrals are truncated there"
        )
    return metrics, notes


def load_iae(
    model: DelayedModel,
    settings: PIDSettings,
    grid: LoopGrid | None = None,
    fixed_samples: int | None = None,
) -> float:
    """IAE of the output after a unit load step at the plant input (inf if unstable or offset).

    The cheap form of :func:`time_domain_metrics` used by the optimiser: one recursive filter on
    the same grid, so its values equal ``metrics["IAE_load"]``.

    Args:
        model: the model.
        settings: the controller.
        grid: the simulation grid (default :func:`loop_grid`).
        fixed_samples: simulate exactly this many samples, without extending the horizon: the
            IAE is then a smooth function of the settings, as a gradient-based optimiser needs.
    """
    grid = grid or loop_grid(model)
    loop = sampled_loop(model, settings, grid.sample_period)
    if not loop_stable(loop.characteristic):
        return math.inf
    finals = final_values(model, settings)
    if finals[1] != 0.0:
        return math.inf
    if fixed_samples is not None:
        w = recursive_filter(loop.forcing, loop.characteristic, np.ones(fixed_samples))
        y = _fir(loop.load_filter, w)
        return float(np.trapezoid(np.abs(y), dx=loop.h))
    responses = step_responses(loop, grid.samples, finals, responses=("load",))
    return float(np.trapezoid(np.abs(responses.y_load), responses.t))


def settled_samples(model: DelayedModel, settings: PIDSettings) -> int:
    """Samples the load response of ``settings`` needs to settle (the adaptive horizon)."""
    grid = loop_grid(model)
    loop = sampled_loop(model, settings, grid.sample_period)
    if not loop_stable(loop.characteristic):
        return grid.samples
    finals = final_values(model, settings)
    return int(step_responses(loop, grid.samples, finals, responses=("load",)).t.size)


#: Loops × characteristic length below which the batched recursion hands its unsettled loops
#: to one recursive filter each: a batch step costs ~7 µs whatever its width, a filter ~1.4 ns
#: per sample and coefficient.
BATCH_MIN_WORK = 3000


def batch_load_iae(
    loops: Sequence[tuple[DelayedModel, PIDSettings]], grid: LoopGrid
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Load-step IAE of many (plant, controller) loops on one grid, and which loops are stable.

    The same numbers as :func:`load_iae` (inf for an unstable loop or one that leaves an offset),
    computed together: every loop's w = (B/P)·step obeys w[k] = Σ B[≤k] − Σ_{i≥1} P_i w[k−i],
    and P is sparse (a few terms from A·Dc, a few from the delayed B·Ny), so one Python loop
    over the samples advances all loops at once with a short gather per sample, instead of one
    dense recursive filter per loop whose length is the whole-sample delay. y_load = Dc·w; the
    horizon is extended (doubled, up to 16 times) for the loops that have not settled, as in
    :func:`step_responses`.
    """
    count_loops = len(loops)
    iae = np.full(count_loops, math.inf)
    stable = np.zeros(count_loops, dtype=bool)
    h = grid.sample_period
    characteristic: list[FloatArray] = []
    numerator: list[FloatArray] = []
    filters: list[FloatArray] = []
    members: list[int] = []
    sampled: list[SampledLoop] = []
    for index, (plant, settings) in enumerate(loops):
        loop = sampled_loop(plant, settings, h)
        if not loop_stable(loop.characteristic):
            continue
        stable[index] = True
        if final_values(plant, settings)[1] != 0.0:
            continue
        members.append(index)
        sampled.append(loop)
        characteristic.append(loop.characteristic)
        numerator.append(loop.forcing)
        filters.append(loop.load_filter)
    if not members:
        return iae, stable
    width = len(members)
    order = max(p.size for p in characteristic)
    dense_p = np.zeros((order, width))
    for column, p in enumerate(characteristic):
        dense_p[: p.size, column] = p
    lags = np.nonzero(np.any(dense_p[1:] != 0.0, axis=1))[0] + 1
    weights = dense_p[lags]
    pad = int(lags.max()) if lags.size else 1
    # the input term Σ_{j≤k} B_j of a unit step, constant once k passes the longest B
    length_b = max(b.size for b in numerator)
    forcing = np.zeros((length_b, width))
    for column, b in enumerate(numerator):
        forcing[: b.size, column] = b
    forcing = np.cumsum(forcing, axis=0)
    taps = max(f.size for f in filters)
    dc = np.zeros((taps, width))
    for column, f in enumerate(filters):
        dc[: f.size, column] = f
    active = np.arange(width)
    history = np.zeros((pad + grid.samples, width))
    count, target = 0, int(grid.samples)
    while True:
        for k in range(count, target):
            drive = forcing[k] if k < length_b else forcing[-1]
            history[pad + k] = drive - np.einsum("ij,ij->j", weights, history[pad + k - lags])
        count = target
        response = dc[0] * history[pad : pad + count]
        for i in range(1, taps):
            response = response + dc[i] * history[pad - i : pad - i + count]
        tail = np.max(np.abs(response[-max(count // 10, 2) :]), axis=0)
        peak = np.max(np.abs(response), axis=0)
        done = tail <= SETTLED_TOLERANCE * np.maximum(peak, 1e-300)
        if count >= grid.samples * MAX_HORIZON_FACTOR:
            done[:] = True
        values = np.trapezoid(np.abs(response), dx=h, axis=0)
        for finished in np.nonzero(done)[0]:
            iae[members[int(active[finished])]] = float(values[finished])
        keep = np.nonzero(~done)[0]
        if keep.size * order < BATCH_MIN_WORK:
            break
        active = active[keep]
        weights, forcing, dc = weights[:, keep], forcing[:, keep], dc[:, keep]
        target = int(2 * count)
        history = np.concatenate((history[:, keep], np.zeros((target - count, keep.size))))
    for slow in keep:
        # the few slow loops left: one recursive filter each extends the horizon cheaply
        loop = sampled[int(active[slow])]
        responses = step_responses(loop, grid.samples, (1.0, 0.0), ("load",))
        iae[members[int(active[slow])]] = float(np.trapezoid(np.abs(responses.y_load), dx=h))
    return iae, stable
