"""The sampled closed loop of a PID around a delayed model, for identification and tuning alike.

One linear discrete loop in q = z^{-1}: the controller u = (Nr·r − Ny·y)/Dc and a plant path
whose characteristic polynomial P(q) and numerators make every unit-step response one IIR
filter, w = (forcing/P)·step, followed by short FIR filters: y after a setpoint step is
``setpoint_filter``·w, after a load step at the plant input ``load_filter``·w (both responses
from rest). Two loops are built this way:

* :func:`discrete_loop`: the loop the experiments run, :class:`engine.controller.DiscretePID`
  (integral by forward differences, derivative filter by backward differences) around the exact
  ZOH plant (fractional delay included): P = A·Dc + B·Ny, forcing B, filters Nr and Dc. Exact at
  the sample instants (it equals :func:`simulate_closed_loop`, the step-by-step loop that also
  applies output limits, to rounding). The closed-loop identification methods fit it.
* :func:`continuous_loop`: the loop of the continuous ideal PID C(s), for the tuning metrics.
  The delay is put at the plant output, y(t) = x(t − d) with x = G0·(u + l), and only y is
  interpolated (linearly) between samples; the rest is discretised exactly: the feedback path
  G0·Cy by its triangle-hold equivalent (exact for piecewise-linear y; Franklin, Powell &
  Workman 1998, §6.3.2) and the setpoint and load steps by ZOH (exact for steps). The error is
  O(h²), against O(h) — half a sample of extra delay — for a sampled controller.

Stability of either loop is decided by the argument principle on P (:func:`loop_stable`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from engine.controller import DiscretePID, PIDSettings
from engine.models import DelayedModel
from engine.simulation import (
    SampledPlantModel,
    controller_canonical_form,
    discretize,
    zoh_pair,
)

# scipy is imported inside the functions that use it (as in engine.simulation): importing this
# module and the tuning metrics built on it (`tdid tune` for an ultimate point, which has no loop
# to simulate, or a console screen) then costs no scipy, ~0.5 s of a cold start.
FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


#: Samples per banded solve of :func:`recursive_filter`: its band is (order + 1) × this, so
#: memory stays bounded however long the response (a horizon doubled to 320 000 samples).
FILTER_BLOCK = 8192
#: Denominator orders above this are filtered by ``lfilter`` (a long whole-sample delay of the
#: experiments' discrete loop): the band would be large, and those callers import scipy.signal
#: anyway. The tuning loops stay below it (at most 100 samples per dead time).
MAX_BANDED_ORDER = 512


def recursive_filter(
    numerator: FloatArray,
    denominator: FloatArray,
    values: FloatArray,
    known: FloatArray | None = None,
) -> FloatArray:
    """``scipy.signal.lfilter(numerator, denominator, values)`` from rest, for 1-D ``values``.

    The output y of the filter B/A is the solution of T_A·y = B·x, T_A the lower-triangular
    banded Toeplitz matrix of A's coefficients, solved by LAPACK's triangular band solver
    (``dtbtrs``, scipy.linalg.lapack): the same forward recursion, agreeing with ``lfilter`` to
    rounding. Why not ``lfilter``: importing scipy.signal is a large part of a cold ``tdid tune``
    (benchmarks/bench_cli_startup.py), which needs nothing else from it, while scipy.linalg
    comes anyway with the scipy.optimize the tuning metrics use. Only A's non-zero coefficients
    are written into the band (a loop's P is sparse: its delay leaves a run of zeros). The
    samples are solved in blocks of :data:`FILTER_BLOCK`; a block's first rows take the previous
    block's last outputs through A's tail (a short convolution), so the blocks make one
    recursion. ``known``, the outputs of the same filter for the first samples of ``values``,
    continues that recursion from where it stopped (a horizon extended), as ``lfilter``'s
    ``zi`` would.
    """
    x = np.asarray(values, dtype=float)
    a = np.trim_zeros(np.asarray(denominator, dtype=float), "b")
    if a.size == 0 or a[0] == 0.0:
        raise ValueError("the filter's leading denominator coefficient must be non-zero")
    count = x.size
    if count == 0:
        return np.zeros(0)
    b = np.asarray(numerator, dtype=float)
    order = a.size - 1
    done = 0 if known is None else min(known.size, count)
    if order > MAX_BANDED_ORDER:
        from scipy import signal

        return np.asarray(signal.lfilter(b, a, x), dtype=float)
    from scipy.linalg import lapack

    forced = np.convolve(b, x)[:count] / a[0]
    a = a / a[0]
    width = max(min(count - done, FILTER_BLOCK), 1)
    band = np.zeros((a.size, width), order="F")
    nonzero = np.flatnonzero(a)
    band[nonzero, :] = a[nonzero, None]
    output = np.empty(count)
    if known is not None:
        output[:done] = known[:done]
    for start in range(done, count, width):
        stop = min(start + width, count)
        rhs = forced[start:stop].copy()
        if start and order:
            # rows start..start+order−1 also see y[start−order..start−1]: Σ_{i>j} a_i·y[k−i]
            previous = output[max(start - order, 0) : start]
            previous = np.concatenate((np.zeros(order - previous.size), previous))
            carried = np.convolve(previous, a)[order : order + min(order, stop - start)]
            rhs[: carried.size] -= carried
        solution, info = lapack.dtbtrs(band[:, : stop - start], rhs, uplo="L", overwrite_b=1)
        if info != 0:
            raise ValueError(f"LAPACK dtbtrs failed (info {info})")
        output[start:stop] = np.asarray(solution, dtype=float).reshape(stop - start)
    return output


def padd(first: FloatArray, second: FloatArray) -> FloatArray:
    """Sum of two polynomials in q given as ascending coefficient arrays."""
    size = max(first.size, second.size)
    total = np.zeros(size)
    total[: first.size] += first
    total[: second.size] += second
    return total


def _times(*factors: FloatArray) -> FloatArray:
    product = np.ones(1)
    for factor in factors:
        product = np.convolve(product, factor)
    return product


@dataclass(frozen=True)
class ControllerPolynomials:
    """A controller as u = (Nr·r − Ny·y)/Dc, ascending powers of q = z^{-1}."""

    dc: FloatArray
    ny: FloatArray
    nr: FloatArray


@dataclass(frozen=True)
class SampledLoop:
    """The closed loop of one controller around one model, as polynomials in q = z^{-1}.

    Attributes:
        h: sample period in seconds.
        characteristic: P(q), with P(0) = 1.
        forcing: numerator of w = (forcing/P)·step.
        setpoint_filter: y after a unit setpoint step is setpoint_filter·w.
        load_filter: y after a unit load step at the plant input is load_filter·w.
        controller: the controller's own law, for its output.
    """

    h: float
    characteristic: FloatArray
    forcing: FloatArray
    setpoint_filter: FloatArray
    load_filter: FloatArray
    controller: ControllerPolynomials

    @property
    def y_from_r(self) -> FloatArray:
        """Numerator of y/r over P."""
        return np.convolve(self.forcing, self.setpoint_filter)

    @property
    def y_from_load(self) -> FloatArray:
        """Numerator of y/l over P (load added to the plant input)."""
        return np.convolve(self.forcing, self.load_filter)

    def response(self, numerator: FloatArray, samples: int) -> FloatArray:
        """Unit-step response of numerator/P over ``samples`` samples (one recursive filter)."""
        return recursive_filter(numerator, self.characteristic, np.ones(samples))

    def controller_output(self, r: FloatArray, y: FloatArray) -> FloatArray:
        """u = (Nr·r − Ny·y)/Dc: the controller's output for given r and y sequences."""
        poly = self.controller
        return recursive_filter(poly.nr, poly.dc, r) - recursive_filter(poly.ny, poly.dc, y)


# --------------------------------------------------------------------------------------------
# The loop of DiscretePID (the experiments' controller) around the exact ZOH plant
# --------------------------------------------------------------------------------------------


def discrete_pid_polynomials(settings: PIDSettings, h: float) -> ControllerPolynomials:
    """Transfer functions of :class:`~engine.controller.DiscretePID` without output limits.

    From its update law: I[k+1] = I[k] + Kc(h/Ti)e[k] gives I = Kc(h/Ti)·q/(1 − q)·e;
    D[k] = a_d D[k−1] + b_d(e_d[k] − e_d[k−1]) with a_d = Td/(Td + N h), b_d = Kc Td N/(Td + N h)
    gives D = b_d(1 − q)/(1 − a_d q)·e_d, e_d = c·r − y; P = Kc(b·r − y). Over the common
    denominator Dc: Ny = Kc(1 − q)(1 − a_d q) + Kc(h/Ti)·q(1 − a_d q) + b_d(1 − q)², Nr alike
    with b and c (the factors without integral or derivative action drop out).

    Args:
        settings: ideal-form settings.
        h: sample period in seconds.
    """
    kc = settings.Kc
    one_minus_q = np.array([1.0, -1.0])
    dc = np.array([1.0])
    if settings.Ti is not None:
        ratio = h / settings.Ti
        ny = kc * np.array([1.0, ratio - 1.0])
        nr = kc * np.array([settings.b, ratio - settings.b])
        dc = one_minus_q
    else:
        ny = np.array([kc])
        nr = np.array([kc * settings.b])
    if settings.Td > 0.0:
        ad = settings.Td / (settings.Td + settings.N * h)
        bd = kc * settings.Td * settings.N / (settings.Td + settings.N * h)
        filter_den = np.array([1.0, -ad])
        derivative = bd * np.convolve(dc, one_minus_q)
        ny = padd(np.convolve(ny, filter_den), derivative)
        nr = padd(np.convolve(nr, filter_den), settings.c * derivative)
        dc = np.convolve(dc, filter_den)
    return ControllerPolynomials(dc=dc, ny=ny, nr=nr)


def zoh_plant(model: DelayedModel, h: float) -> tuple[FloatArray, FloatArray]:
    """(B, A) of the exact ZOH discretization of ``model``, ascending powers of q = z^{-1}.

    For a strictly proper model with distinct, non-zero poles p_i and residues c_i, in closed
    form: with the dead time d = m·h + f (0 ≤ f < h) the input held over [kh, kh + f) is the
    previous sample's, so each mode c_i/(s − p_i) contributes

        [c_i(e^{p_i(h−f)} − 1)/p_i · q^{m+1} + c_i(e^{p_i h} − e^{p_i(h−f)})/p_i · q^{m+2}]
        / (1 − e^{p_i h} q)

    (for a FOPDT, p = −1/τ, c = K/τ: K[(1 − β)q^{m+1} + (β − a)q^{m+2}]/(1 − a q),
    a = e^{−h/τ}, β = e^{−(h−f)/τ}). These are the polynomials :func:`engine.simulation.discretize`
    gives from matrix exponentials, in a tenth of the time, which matters to the exact variants'
    hundreds of loop evaluations. Repeated or zero poles (τ1 = τ2, an integrator), and biproper
    models, use discretize.
    """
    num, den = model.rational()
    num = np.trim_zeros(np.asarray(num, dtype=float), "f")
    den = np.trim_zeros(np.asarray(den, dtype=float), "f")
    poles = np.roots(den) if den.size > 1 else np.zeros(0)
    scale = float(np.max(np.abs(poles))) if poles.size else 0.0
    distinct = poles.size > 0 and all(
        abs(poles[i] - poles[j]) > 1e-3 * scale
        for i in range(poles.size)
        for j in range(i + 1, poles.size)
    )
    if num.size >= den.size or not distinct or np.min(np.abs(poles)) <= 1e-9 * scale:
        return discretize(model, h).transfer_function()
    delay = model.dead_time
    m = math.floor(delay / h + 1e-12)
    fraction = delay - m * h
    if fraction < 1e-12 * h:
        fraction = 0.0
    derivative = np.polyder(den)
    a_total = np.ones(1, dtype=complex)
    terms: list[tuple[NDArray[np.complex128], complex]] = []
    for pole in poles:
        residue = np.polyval(num, pole) / np.polyval(derivative, pole)
        decay = np.exp(pole * h)
        partial = np.exp(pole * (h - fraction))
        b = np.zeros(m + 3, dtype=complex)
        b[m + 1] = residue * (partial - 1.0) / pole
        b[m + 2] = residue * (decay - partial) / pole
        terms.append((b, decay))
        a_total = np.convolve(a_total, [1.0, -decay])
    b_total = np.zeros(m + 3 + poles.size, dtype=complex)
    for i, (b, _) in enumerate(terms):
        others = np.ones(1, dtype=complex)
        for j, (_, decay) in enumerate(terms):
            if j != i:
                others = np.convolve(others, [1.0, -decay])
        product = np.convolve(b, others)
        b_total[: product.size] += product
    b_real = np.real(b_total)
    b_real = np.trim_zeros(b_real, "b") if np.any(b_real) else np.zeros(1)
    return np.asarray(b_real, dtype=float), np.asarray(np.real(a_total), dtype=float)


def measured_before_driven(b: FloatArray, a: FloatArray) -> FloatArray:
    """B with a direct term u[k] → y[k] moved one sample later (B(0) = 0).

    A biproper model without delay would feed u[k] straight into y[k]; a real plant is measured
    before it is driven, as :class:`engine.simulation.SampledPlantModel` does.
    """
    if b[0] == 0.0:
        return b
    direct = b[0] / a[0] * a
    shifted = padd(padd(b, -direct), np.concatenate(([0.0], direct)))
    shifted[0] = 0.0
    return shifted


def discrete_loop(model: DelayedModel, settings: PIDSettings, h: float) -> SampledLoop:
    """The loop of :class:`DiscretePID` (no limits) around the exact ZOH ``model``, from rest.

    P = A·Dc + B·Ny; y/r = B·Nr/P, y/l = B·Dc/P. A derivative on the setpoint (c > 0) kicks at
    the step, as a running controller does.
    """
    b, a = zoh_plant(model, h)
    b = measured_before_driven(np.asarray(b, dtype=float), np.asarray(a, dtype=float))
    poly = discrete_pid_polynomials(settings, h)
    characteristic = padd(np.convolve(a, poly.dc), np.convolve(b, poly.ny))
    return SampledLoop(h, characteristic, b, poly.nr, poly.dc, poly)


def closed_loop_transfer_function(
    model: DelayedModel, settings: PIDSettings, sample_period: float
) -> tuple[FloatArray, FloatArray]:
    """(b, a) of y/r = B·Nr/P of :func:`discrete_loop` in powers of z^{-1}, for ``lfilter``.

    For the P or PI with b = 1 of the closed-loop tests this is T = GC/(1 + GC).
    """
    loop = discrete_loop(model, settings, sample_period)
    return np.asarray(loop.y_from_r, dtype=float), np.asarray(loop.characteristic, dtype=float)


def closed_loop_step(
    model: DelayedModel,
    settings: PIDSettings,
    sample_period: float,
    samples: int,
    with_input: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """Unit setpoint-step response (z, Δu) of :func:`discrete_loop`, from rest, step at sample 0.

    One recursive filter each on y/r = B·Nr/P and u/r = A·Nr/P. Identical to
    :func:`simulate_closed_loop` while the controller output stays inside its limits. With
    ``with_input=False`` the returned Δu is empty (saves one filter in the optimisers).
    """
    loop = discrete_loop(model, settings, sample_period)
    step = np.ones(samples)
    z = recursive_filter(loop.y_from_r, loop.characteristic, step)
    if not with_input:
        return z, np.zeros(0)
    a_plant = zoh_plant(model, sample_period)[1]
    du = recursive_filter(np.convolve(loop.controller.nr, a_plant), loop.characteristic, step)
    return z, du


def simulate_closed_loop(
    model: DelayedModel,
    settings: PIDSettings,
    setpoint: FloatArray,
    sample_period: float,
    *,
    u0: float = 0.0,
    y0: float = 0.0,
    input_min: float = -math.inf,
    input_max: float = math.inf,
) -> tuple[FloatArray, FloatArray]:
    """The loop of :func:`engine.runner.run_experiment` around ``model``, without noise.

    Each sample: read y = y0 + plant output, u = DiscretePID.update(r, y) (clamped to the input
    limits), apply u over the next sample period (exact ZOH, fractional delay included). The
    nonlinear form of :func:`discrete_loop`, for records whose controller output hit a limit.

    Args:
        model: plant model in deviation variables around (u0, y0).
        settings: the controller (same ideal-form settings as the experiment).
        setpoint: r at each sample (absolute units).
        sample_period: h in seconds.
        u0: controller bias and plant operating input.
        y0: plant output at rest at u0.
        input_min: lowest input (the controller's output limit, as in the runner).
        input_max: highest input.

    Returns:
        (y, u) at each sample.
    """
    plant = SampledPlantModel(model, sample_period)
    controller = DiscretePID(
        settings, sample_period, output_min=input_min, output_max=input_max, bias=u0
    )
    r = np.asarray(setpoint, dtype=float)
    y = np.empty(r.size)
    u = np.empty(r.size)
    for k in range(r.size):
        y[k] = y0 + plant.output()
        u[k] = controller.update(float(r[k]), float(y[k]))
        plant.advance(u[k] - u0)
    return y, u


# --------------------------------------------------------------------------------------------
# The loop of the continuous PID
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _RationalSteps:
    """ZOH numerators of G0, G0/s and G0/s² (delay-free) over A, A(1 − q), A(1 − q)²."""

    a: FloatArray
    z0: FloatArray
    z1: FloatArray
    z2: FloatArray
    #: (A, B, C, D) of the rational part and its ZOH (Φ, Γ), for :func:`_filtered_steps`
    state_space: tuple[FloatArray, FloatArray, FloatArray, float]
    zoh: tuple[FloatArray, FloatArray]


def _step_samples(
    a_mat: FloatArray, b_vec: FloatArray, outputs: FloatArray, h: float, count: int
) -> FloatArray:
    """Rows of ``outputs`` @ x[k] for a unit step input from rest, k = 0..count−1 (exact ZOH)."""
    phi, gamma = zoh_pair(a_mat, b_vec, h)
    state = np.zeros(a_mat.shape[0])
    samples = np.empty((count, outputs.shape[0]))
    for k in range(count):
        samples[k] = outputs @ state
        state = phi @ state + gamma
    return samples


def _numerator(denominator: FloatArray, step: FloatArray, degree: int) -> FloatArray:
    """Z with Z/denominator the ZOH transfer function whose unit-step samples are ``step``."""
    impulse = np.diff(np.concatenate(([0.0], step)))
    return np.convolve(denominator, impulse)[: degree + 1]


def _poles_polynomial(den: FloatArray, h: float) -> FloatArray:
    """A(q) = Π(1 − e^{p_i h} q) over the poles p_i of ``den``."""
    poles = np.roots(den) if den.size > 1 else np.zeros(0)
    return np.asarray(np.real(np.poly(np.exp(poles * h))), dtype=float)


@lru_cache(maxsize=512)
def _rational_steps(num: tuple[float, ...], den: tuple[float, ...], h: float) -> _RationalSteps:
    """Cached per rational part and h: the optimiser and the model-error corners share them."""
    numerator, denominator = np.array(num), np.array(den)
    n = np.trim_zeros(denominator, "f").size - 1
    a_mat, b_vec, c_vec, d_term = controller_canonical_form(numerator, denominator)
    # states [x; ∫y; ∫∫y], input u: y = C x + D u
    size = n + 2
    big = np.zeros((size, size))
    big[:n, :n] = a_mat
    big[n, :n] = c_vec
    big[n + 1, n] = 1.0
    drive = np.zeros(size)
    drive[:n] = b_vec
    drive[n] = d_term
    outputs = np.zeros((3, size))
    outputs[0, :n] = c_vec
    outputs[1, n] = 1.0
    outputs[2, n + 1] = 1.0
    steps = _step_samples(big, drive, outputs, h, n + 4)
    steps[:, 0] += d_term  # the direct term of y for k ≥ 0
    a = _poles_polynomial(denominator, h)
    one_minus_q = np.array([1.0, -1.0])
    z0 = _numerator(a, steps[:, 0], n)
    z1 = _numerator(np.convolve(a, one_minus_q), steps[:, 1], n + 1)
    z2 = _numerator(_times(a, one_minus_q, one_minus_q), steps[:, 2], n + 2)
    for array in (a, z0, z1, z2):
        array.flags.writeable = False  # cached: shared by every caller
    # the first n states (a static gain's realisation has one undriven state, n = 0 here)
    zoh = zoh_pair(a_mat[:n, :n], b_vec[:n], h)
    return _RationalSteps(a, z0, z1, z2, (a_mat, b_vec, c_vec, d_term), zoh)


@lru_cache(maxsize=1024)
def _filtered_steps(
    num: tuple[float, ...], den: tuple[float, ...], h: float, filter_time: float
) -> FloatArray:
    """ZOH numerator of G0/(1 + Tf s) over A(1 − e^{−h/Tf} q).

    The filter state f obeys Tf·f' = y − f with y = Cx + D the plant's step response, so over
    one sample f[k+1] = a·f[k] + C·W·x[k]/Tf + C(Γ − W·B) + D(1 − a), a = e^{−h/Tf},
    W = (A + I/Tf)^{-1}(Φ − a I) (the integrals of e^{−(h−σ)/Tf}·x(kh + σ) in closed form), from
    the plant's cached ZOH (Φ, Γ); when −1/Tf is a pole of the plant, one matrix exponential of
    the plant and filter together.
    """
    rational = _rational_steps(num, den, h)
    a_mat, b_vec, c_vec, d_term = rational.state_space
    phi, gamma = rational.zoh
    n = a_mat.shape[0]
    a_f = math.exp(-h / filter_time)
    shifted = a_mat + np.eye(n) / filter_time
    steps: FloatArray
    if n and np.linalg.cond(shifted) < 1e8:
        w = np.linalg.solve(shifted, phi - a_f * np.eye(n))
        gain = c_vec @ w / filter_time
        constant = float(c_vec @ (gamma - w @ b_vec)) + d_term * (1.0 - a_f)
        x = np.zeros(n)
        f = 0.0
        values = np.empty(n + 3)
        for k in range(n + 3):
            values[k] = f
            f = a_f * f + float(gain @ x) + constant
            x = phi @ x + gamma
        steps = values[:, None]
    else:
        big = np.zeros((n + 1, n + 1))
        big[:n, :n] = a_mat
        big[n, :n] = c_vec / filter_time
        big[n, n] = -1.0 / filter_time
        drive = np.zeros(n + 1)
        drive[:n] = b_vec
        drive[n] = d_term / filter_time
        outputs = np.zeros((1, n + 1))
        outputs[0, n] = 1.0
        steps = _step_samples(big, drive, outputs, h, n + 3)
    a = np.convolve(rational.a, [1.0, -math.exp(-h / filter_time)])
    zf = _numerator(a, steps[:, 0], n + 1)
    zf.flags.writeable = False
    return zf


def _delay_operator(delay: float, h: float) -> FloatArray:
    """q^m((1 − φ) + φq) for d = (m + φ)h: the delay, with linear interpolation between samples."""
    m = math.floor(delay / h + 1e-9)
    phi = delay / h - m
    if phi < 1e-9:
        phi = 0.0
    operator = np.zeros(m + 2 if phi > 0.0 else m + 1)
    operator[m] = 1.0 - phi
    if phi > 0.0:
        operator[m + 1] = phi
    return operator


def continuous_loop(model: DelayedModel, settings: PIDSettings, h: float) -> SampledLoop:
    """The loop of the continuous ideal PID around ``model`` sampled at h, accurate to O(h²).

    C(s): u = Kc(b·r − y) + (Kc/Ti)∫(r − y) + Kc·Td·s/(1 + Tf s)·(c·r − y), Tf = Td/N. With the
    delay at the plant output (y(t) = x(t − d), x = G0·(u + l), the same loop for a linear
    plant) the sampled loop is x = Fr·r + Fl·l − H·y, y = Δ·x, where

    * H is the triangle-hold equivalent of G0·Cy (Cy the controller from −y): exact when y is
      linear between samples, H = ((1 − q)/(h q))·ZOH(G0·Cy/s);
    * Fr and Fl are the ZOH equivalents of G0·Cr and G0: exact for steps of r and l;
    * Δ = q^m((1 − φ) + φq) interpolates x linearly at t − d, d = (m + φ)h.

    With ZOH numerators Z0, Z1, Z2 of G0, G0/s, G0/s² over A, A(1 − q), A(1 − q)² and Zf of
    G0/(1 + Tf s) over A(1 − a q), a = e^{−h/Tf}, and Dc = (1 − q)^I (1 − a q)^D (I, D: integral
    and derivative action present): H = Hn/(A·Dc) with
    h q·Hn = Kc·Z1·Dc + (Kc/Ti)·Z2·(1 − aq)^D + Kc·Td·Zf·(1 − q)^{1+I}, and
    Fr·A·Dc = Kc·b·Z0·Dc + (Kc/Ti)·Z1·(1 − aq)^D + Kc·c·N·(Z0(1 − aq) − Zf)(1 − q)^I,
    Fl·A·Dc = Z0·Dc. So P = A·Dc + Δ·Hn, forcing Δ, filters Fr·A·Dc and Z0·Dc.

    The controller output at the samples: u = (Nr·r − Ny·y)/Dc with Nr/Dc the exact samples of
    C's response to a step of r (Kc(b + t/Ti + c·N·e^{−t/Tf})) and Ny/Dc the triangle-hold
    equivalent of Cy: Kc + (Kc h/(2 Ti))(1 + q)/(1 − q) + (Kc Td (1 − a)/h)(1 − q)/(1 − aq).
    """
    num, den = model.rational()
    key_num = tuple(float(v) for v in num)
    key_den = tuple(float(v) for v in den)
    steps = _rational_steps(key_num, key_den, float(h))
    kc = settings.Kc
    conv = np.convolve
    z0, z1 = steps.z0, steps.z1
    h_q = kc * z1
    setpoint = kc * settings.b * z0
    ny = np.array([kc])
    nr = np.array([kc * settings.b])
    dc = np.ones(1)
    if settings.Ti is not None:
        # the products with Dc = (1 − q), before any derivative filter
        gain_i = kc / settings.Ti
        one_minus_q = np.array([1.0, -1.0])
        h_q = padd(conv(h_q, one_minus_q), gain_i * steps.z2)
        setpoint = padd(conv(setpoint, one_minus_q), gain_i * z1)
        ny = kc * np.array([1.0 + h / (2.0 * settings.Ti), h / (2.0 * settings.Ti) - 1.0])
        nr = kc * np.array([settings.b, h / settings.Ti - settings.b])
        dc = one_minus_q
    load = conv(z0, dc)
    if settings.Td > 0.0:
        filter_time = settings.Td / settings.N
        a_f = math.exp(-h / filter_time)
        pole_d = np.array([1.0, -a_f])
        zf = _filtered_steps(key_num, key_den, float(h), filter_time)
        after = conv(dc, np.array([1.0, -1.0]))  # (1 − q)^{1+I}
        kick = kc * settings.c * settings.N
        h_q = padd(conv(h_q, pole_d), kc * settings.Td * conv(zf, after))
        setpoint = padd(conv(setpoint, pole_d), kick * conv(padd(conv(z0, pole_d), -zf), dc))
        ny = padd(conv(ny, pole_d), kc * settings.Td * (1.0 - a_f) / h * after)
        nr = padd(conv(nr, pole_d), kick * after)
        dc = conv(dc, pole_d)
        load = conv(load, pole_d)
    hn = h_q[1:] / h  # every Z has Z(0) = 0 (G0/s and G0/(1 + Tf s) are strictly proper)
    delay = _delay_operator(model.dead_time, h)
    characteristic = padd(conv(steps.a, dc), conv(delay, hn))
    lead = float(characteristic[0])
    return SampledLoop(
        h=h,
        characteristic=characteristic / lead,
        forcing=delay / lead,
        setpoint_filter=setpoint,
        load_filter=load,
        controller=ControllerPolynomials(dc=dc, ny=ny, nr=nr),
    )


# --------------------------------------------------------------------------------------------
# Stability
# --------------------------------------------------------------------------------------------

_NEAR_ZERO = np.geomspace(1e-9, 0.5, 160)
#: The starting grid of θ for :func:`loop_stable`: uniform plus geometric near θ = 0.
_CIRCLE_GRID = np.unique(
    np.concatenate((np.linspace(-math.pi, math.pi, 257), _NEAR_ZERO, -_NEAR_ZERO, np.zeros(1)))
)


def _nonzero_blocks(coefficients: FloatArray) -> list[tuple[int, FloatArray]]:
    """(offset, coefficients) of the runs of P separated by long runs of zeros.

    P is sparse: the whole-sample delay puts its feedback part m places after A·Dc, with zeros
    between, so P(q) = Σ q^offset·block(q) is evaluated with a few short polynomials.
    """
    nonzero = np.flatnonzero(coefficients)
    if nonzero.size == 0:
        return [(0, np.zeros(1))]
    # a block ends where the next non-zero coefficient is more than 4 places on
    gaps = np.flatnonzero(np.diff(nonzero) > 4)
    starts = [int(nonzero[0]), *nonzero[gaps + 1].tolist()]
    ends = [*nonzero[gaps].tolist(), int(nonzero[-1])]
    return [(start, coefficients[start : end + 1]) for start, end in zip(starts, ends, strict=True)]


@lru_cache(maxsize=256)
def _circle_grid_rotation(offset: int) -> ComplexArray:
    """e^{j·offset·θ} on :data:`_CIRCLE_GRID`: the same few offsets recur for every loop of one
    model (its whole-sample delay), so they are computed once per process."""
    rotation: ComplexArray = np.exp(1j * offset * _CIRCLE_GRID)
    rotation.flags.writeable = False  # cached: shared by every caller
    return rotation


_CIRCLE_GRID_Q = np.exp(1j * _CIRCLE_GRID)


def _on_unit_circle(blocks: list[tuple[int, FloatArray]], theta: FloatArray) -> ComplexArray:
    """P(e^{jθ}) from its sparse blocks; e^{j·offset·θ} exactly, not as a power."""
    on_grid = theta is _CIRCLE_GRID
    q = _CIRCLE_GRID_Q if on_grid else np.exp(1j * theta)
    total = np.zeros(theta.shape, dtype=complex)
    for offset, block in blocks:
        rotation = _circle_grid_rotation(offset) if on_grid else np.exp(1j * offset * theta)
        total += rotation * np.polyval(block[::-1], q)
    return total


def loop_stable(characteristic: FloatArray) -> bool:
    """Whether P(q) has no zero in the closed unit disc |q| ≤ 1 (all loop poles |z| < 1).

    Argument principle: P has no zero inside the unit circle exactly when P(e^{jθ}) winds zero
    times about the origin as θ goes once round. P is evaluated on a grid of θ that is uniform
    (256 intervals) plus geometric towards θ = 0, where a small sample period crowds the slow loop
    poles (z = e^{-h/T} ≈ 1); every interval where the phase of P turns by more than π/4 is then
    subdivided until none does, so no turn is missed. A value of P close to zero on the circle (a
    pole on |z| = 1) counts as unstable.
    """
    coefficients = np.asarray(characteristic, dtype=float)
    blocks = _nonzero_blocks(coefficients)
    scale = float(np.sum(np.abs(coefficients)))
    theta = _CIRCLE_GRID
    for _ in range(30):
        values = _on_unit_circle(blocks, theta)
        if float(np.min(np.abs(values))) < 1e-13 * scale:
            return False
        steps = np.angle(values[1:] / values[:-1])
        coarse = np.nonzero(np.abs(steps) > math.pi / 4.0)[0]
        if coarse.size == 0:
            return abs(float(np.sum(steps)) / (2.0 * math.pi)) < 0.5
        # theta runs from −π to π inclusive, so the steps close the circle; subdivide the
        # intervals where the phase turned too fast
        fractions = np.linspace(0.0, 1.0, 9)[1:-1]
        inserted = theta[coarse, None] + np.outer(theta[coarse + 1] - theta[coarse], fractions)
        theta = np.sort(np.concatenate((theta, inserted.ravel())))
    return False
