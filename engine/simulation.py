"""Sampled simulation of delayed models, exact at the sample instants for a zero-order-hold input.

The delay d is split into whole samples and a fraction, d = m·h + φ with 0 ≤ φ < h. Over one
sample interval the delayed ZOH input takes two values, so the exact discrete state equation is
(Åström & Wittenmark, *Computer-Controlled Systems*, 3rd ed., section 2.3):

    x[k+1] = Φ x[k] + Γ0 u[k-m] + Γ1 u[k-m-1]
    Φ  = e^{Ah},
    Γ0 = ∫_0^{h-φ} e^{As} ds · B,
    Γ1 = e^{A(h-φ)} ∫_0^{φ} e^{As} ds · B,
    y[k] = C x[k] + D u(kh - d).

Both integrals come from one matrix exponential of the augmented matrix [[A, B], [0, 0]]
(scipy.linalg.expm). Nothing is approximated: for a FOPDT or SOPDT step response the samples equal
the analytic response to rounding error, whatever d/h is.

Two forms are offered: :func:`simulate` runs a whole input sequence in one ``scipy.signal.sosfilt``
call (fast, for identification fits and benchmarks); :class:`SampledPlantModel` advances one sample
at a time (for simulated plants driven by the experiment runner).

Why second-order sections and not one polynomial: for a small sample period the poles e^{p h}
crowd near z = 1 and the coefficients of one high-order polynomial (``ss2tf``) lose most of their
digits to cancellation (1e-7 error on 1/(s+1)^4 at h = 0.01 s). Poles (eigenvalues of Φ) and
zeros (generalized eigenvalues of the Rosenbrock pencil) are computed backward-stably from the
state-space form and factored into sections, which keeps the error at 1e-12.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

# scipy is imported inside the functions that use it: building a simulated plant (the console's
# first screen, `tdid --help`) then costs no scipy import (~0.6 s); the first discretization
# pays it once, in whatever thread opens the plant.
from engine.errors import ModelError
from engine.models import DelayedModel

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DiscreteDelaySystem:
    """Exact ZOH discretization of a delayed model at sample period ``h``.

    Attributes:
        phi: Φ = e^{Ah}, shape (n, n).
        gamma0: Γ0, shape (n,).
        gamma1: Γ1, shape (n,).
        c: output row C, shape (n,).
        d: feed-through D (non-zero only for a biproper rational part).
        whole_samples: m = floor(d/h).
        fraction: φ = d - m·h, seconds, 0 ≤ φ < h.
        h: sample period in seconds.
    """

    phi: FloatArray
    gamma0: FloatArray
    gamma1: FloatArray
    c: FloatArray
    d: float
    whole_samples: int
    fraction: float
    h: float

    @property
    def order(self) -> int:
        return int(self.phi.shape[0])

    @property
    def feedthrough_delay(self) -> int:
        """Samples between u[k] and the D term of y: the index of u seen at t = kh - d."""
        return self.whole_samples + (1 if self.fraction > 0.0 else 0)

    def sections(self) -> tuple[FloatArray, int]:
        """Second-order sections of the sampled system and the whole-sample input delay.

        Returns:
            (sos, delay): ``sosfilt(sos, u shifted by delay samples)`` gives y[k]. The delay is
            m plus the relative degree of the sampled rational part (zpk2sos drops that factor).
        """
        n = self.order
        if self.fraction > 0.0:
            # State [x[k]; w[k-1]] carries the previous delayed input, which Γ1 multiplies.
            a = np.zeros((n + 1, n + 1))
            a[:n, :n] = self.phi
            a[:n, n] = self.gamma1
            b = np.zeros(n + 1)
            b[:n] = self.gamma0
            b[n] = 1.0
            c = np.zeros(n + 1)
            c[:n] = self.c
            c[n] = self.d
            feedthrough = 0.0
        else:
            a, b, c, feedthrough = self.phi, self.gamma0, self.c, self.d
        size = a.shape[0]
        if size == 0:
            return np.array([[feedthrough, 0.0, 0.0, 1.0, 0.0, 0.0]]), self.whole_samples
        pencil = np.zeros((size + 1, size + 1))
        pencil[:size, :size] = a
        pencil[:size, size] = b
        pencil[size, :size] = c
        pencil[size, size] = feedthrough
        mass = np.zeros((size + 1, size + 1))
        mass[:size, :size] = np.eye(size)
        from scipy import linalg, signal

        with np.errstate(divide="ignore", invalid="ignore"):
            candidates = linalg.eigvals(pencil, mass)
        zeros = candidates[np.isfinite(candidates) & (np.abs(candidates) < 1e10)]
        poles = linalg.eigvals(a)
        relative_degree = size - zeros.size
        if relative_degree == 0:
            gain = feedthrough
        else:
            # First non-zero Markov parameter C A^{r-1} B is the high-frequency gain.
            vector = b.copy()
            for _ in range(relative_degree - 1):
                vector = a @ vector
            gain = float(c @ vector)
        if gain == 0.0:
            return np.array([[0.0, 0.0, 0.0, 1.0, 0.0, 0.0]]), 0
        sos = _single_real_section(zeros, poles, gain) if size <= 2 else None
        if sos is None:
            sos = np.asarray(np.real(signal.zpk2sos(zeros, poles, gain)), dtype=float)
        return sos, self.whole_samples + relative_degree

    def transfer_function(self) -> tuple[FloatArray, FloatArray]:
        """(b, a) in ascending powers of z^{-1}, for ``scipy.signal.lfilter``.

        One polynomial: fine for low orders and for building closed loops; for long simulations of
        higher orders prefer :meth:`sections` (see the module docstring).
        """
        n = self.order
        if n == 0:
            b = np.zeros(self.feedthrough_delay + 1)
            b[-1] = self.d
            return b, np.array([1.0])
        a = np.real(np.poly(self.phi)).astype(float)
        num0 = _ss_numerator(self.phi, self.gamma0, self.c)
        num1 = _ss_numerator(self.phi, self.gamma1, self.c)
        length = self.whole_samples + 2 + n
        b = np.zeros(max(length, self.feedthrough_delay + n + 1))
        m = self.whole_samples
        b[m : m + n + 1] += num0
        b[m + 1 : m + n + 2] += num1
        q = self.feedthrough_delay
        b[q : q + n + 1] += self.d * a
        return np.trim_zeros(b, "b") if np.any(b) else np.zeros(1), a


def _single_real_section(
    zeros: NDArray[np.complex128], poles: NDArray[np.complex128], gain: float
) -> FloatArray | None:
    """The one section of a system with at most two poles, all roots real; None otherwise.

    ``scipy.signal.zpk2sos`` (pairing "nearest") pads the roots with zeros at the origin to two
    of each, takes a root as real when its imaginary part is within 100 ε of its modulus, and
    with one section has nothing to pair: b = k·poly(zeros), a = poly(poles). Both products of
    two roots are symmetric in them, so this is its result bit for bit (tests/unit/
    test_simulation.py compares the two over random models), without its general pairing
    machinery, which was 45 % of a simulation's cost in a prediction-error fit (issue 11, item 4).
    """
    roots = []
    for values in (zeros, poles):
        padded = np.zeros(2, dtype=complex)
        padded[: values.size] = values
        if np.any(np.abs(padded.imag) > 100.0 * np.finfo(float).eps * np.abs(padded)):
            return None
        roots.append(padded.real)
    sos = np.empty((1, 6))
    one = np.ones(1)
    for offset, (first, second) in ((0, roots[0]), (3, roots[1])):
        sos[0, offset : offset + 3] = np.convolve(np.convolve(one, [1.0, -first]), [1.0, -second])
    sos[0, :3] *= gain
    return sos


def _ss_numerator(phi: FloatArray, gamma: FloatArray, c: FloatArray) -> FloatArray:
    """Numerator of C(zI - Φ)^{-1}Γ as z^{-1} coefficients of length n+1 (first is zero)."""
    from scipy import signal

    num, _ = signal.ss2tf(phi, gamma.reshape(-1, 1), c.reshape(1, -1), np.zeros((1, 1)))
    return np.asarray(np.real(num[0]), dtype=float)


#: Longest dead time the simulation holds, in samples: its delay line is that many floats (16 MB)
#: and is shifted every sample. Beyond it a run could never end or show its response
#: (issue 12 item 11: ``fopdt:d=1e15`` asked numpy for 142 PiB; ``d=10000`` at h = 1e-4 s
#: reached 845 MiB and never ended).
MAX_DELAY_SAMPLES = 2_000_000


def discretize(model: DelayedModel, h: float) -> DiscreteDelaySystem:
    """Exact ZOH discretization of ``model`` at sample period ``h`` seconds.

    Raises:
        ModelError: ``h`` is not a positive finite number, or the dead time is more than
            :data:`MAX_DELAY_SAMPLES` samples.
    """
    if not (math.isfinite(h) and h > 0.0):
        raise ModelError(f"sample period must be > 0 s, got {h!r}")
    if model.dead_time / h > MAX_DELAY_SAMPLES:
        raise ModelError(
            f"the dead time {model.dead_time:g} s is {model.dead_time / h:.3g} samples at "
            f"{h:g} s; the simulation holds at most {MAX_DELAY_SAMPLES:,} (use a larger --dt)",
            key="d",
        )
    num, den = model.rational()
    # at least one state: a static gain is one state that nothing drives
    a_mat, b_vec, c_vec, direct = controller_canonical_form(num, den)
    delay = model.dead_time
    m = math.floor(delay / h + 1e-12)
    fraction = delay - m * h
    if fraction < 1e-12 * h:
        fraction = 0.0
    phi, _ = zoh_pair(a_mat, b_vec, h)
    phi_rest, int_rest = zoh_pair(a_mat, b_vec, h - fraction)
    _, int_frac = zoh_pair(a_mat, b_vec, fraction)
    gamma0 = int_rest
    gamma1 = phi_rest @ int_frac
    return DiscreteDelaySystem(
        phi=phi,
        gamma0=gamma0,
        gamma1=gamma1,
        c=c_vec,
        d=direct,
        whole_samples=m,
        fraction=fraction,
        h=h,
    )


def controller_canonical_form(
    num: FloatArray, den: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """(A, B, C, D) of num/den in controller canonical form, the realisation
    ``scipy.signal.tf2ss`` returns: A = scipy.linalg.companion(den) (first row −den[1:]/den[0],
    ones below the diagonal), B = e1, C = num[1:] − num[0]·den[1:], D = num[0] with num padded to
    den's length, both divided by den[0]; a static gain is one state that nothing drives.

    Built here, not by ``tf2ss``: the tuning loop then needs no scipy.signal (see
    :func:`engine.loop.recursive_filter`), and a numerator is taken as it is: ``tf2ss`` drops
    leading numerator coefficients below 1e-14 whatever the model's scale and warns about it on
    stderr (a fit whose gain vanished printed that before the CLI's one line). B and C are
    vectors (one input, one output)."""
    from scipy import linalg

    denominator = np.trim_zeros(np.asarray(den, dtype=float), "f")
    numerator = np.trim_zeros(np.asarray(num, dtype=float), "f")
    if denominator.size == 0 or numerator.size > denominator.size:
        raise ValueError("the rational part must be proper with a non-zero denominator")
    numerator = np.concatenate((np.zeros(denominator.size - numerator.size), numerator))
    numerator, denominator = numerator / denominator[0], denominator / denominator[0]
    order = denominator.size - 1
    if order == 0:
        return np.zeros((1, 1)), np.zeros(1), np.zeros(1), float(numerator[0])
    a_mat = np.asarray(linalg.companion(denominator), dtype=float)
    b_vec = np.zeros(order)
    b_vec[0] = 1.0
    c_vec = numerator[1:] - numerator[0] * denominator[1:]
    return a_mat, b_vec, c_vec, float(numerator[0])


def zoh_pair(a_mat: FloatArray, b_vec: FloatArray, tau: float) -> tuple[FloatArray, FloatArray]:
    """(e^{Aτ}, ∫_0^τ e^{As} ds·B) for one input, from one exponential of the augmented matrix
    [[A, B], [0, 0]]: the exact ZOH over τ."""
    n = a_mat.shape[0]
    augmented = np.zeros((n + 1, n + 1))
    augmented[:n, :n] = a_mat
    augmented[:n, n] = b_vec
    from scipy import linalg

    exponential = linalg.expm(augmented * tau)
    return exponential[:n, :n], exponential[:n, n]


def simulate(model: DelayedModel, u: ArrayLike, h: float) -> FloatArray:
    """Output samples y[k] of ``model`` for a ZOH input sequence u[k], from rest.

    The system starts at the steady state of u = 0 (deviation variables): pass ``u - u0`` and add
    ``y0`` for an operating point. Exact at the sample instants (see the module docstring).

    Args:
        model: the delayed model.
        u: input samples, held constant over each sample period.
        h: sample period in seconds.

    Returns:
        y[k] at t = k·h, same length as ``u``.
    """
    system = discretize(model, h)
    sos, delay = system.sections()
    samples = np.asarray(u, dtype=float)
    shifted = np.zeros_like(samples)
    if delay < samples.size:
        shifted[delay:] = samples[: samples.size - delay]
    from scipy import signal

    return np.asarray(signal.sosfilt(sos, shifted), dtype=float)


class SampledPlantModel:
    """A delayed model advanced one sample at a time, exact for a ZOH input.

    Call :meth:`output` to get y[k] (measured before u[k] is applied), then :meth:`advance` with
    u[k]. The state starts at rest (deviation variables). For a biproper model with no delay the
    feed-through term uses the previous input: a real plant is measured before it is driven.
    """

    def __init__(self, model: DelayedModel, h: float) -> None:
        self.system = discretize(model, h)
        self._state = np.zeros(self.system.order)
        # u[k-j] for j = 0..m+1, newest first; room for the feed-through index as well. A ring
        # (newest at _newest): shifting the whole line every sample made long delays O(d/h) per
        # sample (d = 200 s at h = 1e-4 s did not finish a 2-s run in 120 s).
        self._history = np.zeros(self.system.whole_samples + 2)
        self._newest = 0
        self._step = 0

    def output(self) -> float:
        """y[k] at the current sample (±inf or nan once an absurd input overflowed the state:
        IEEE arithmetic, without numpy's warning, because the runner refuses a non-finite
        output and says so in its one line)."""
        system = self.system
        with np.errstate(over="ignore", invalid="ignore"):
            value = float(system.c @ self._state) if system.order else 0.0
        if system.d != 0.0:
            # history[0] is u[k-1]: u(kh - d) is u[k - q], q = feed-through delay, q >= 1 used.
            q = max(system.feedthrough_delay, 1)
            value += system.d * float(self._past(q - 1))
        return value

    def advance(self, u: float) -> None:
        """Apply u[k] over [kh, (k+1)h) and move to sample k+1."""
        self._newest = (self._newest - 1) % self._history.size
        self._history[self._newest] = u
        m = self.system.whole_samples
        if self.system.order:
            with np.errstate(over="ignore", invalid="ignore"):  # see output()
                self._state = (
                    self.system.phi @ self._state
                    + self.system.gamma0 * self._past(m)
                    + self.system.gamma1 * self._past(m + 1)
                )
        self._step += 1

    def _past(self, j: int) -> float:
        """u[k-1-j] after the latest :meth:`advance` (j = 0: the newest input)."""
        return float(self._history[(self._newest + j) % self._history.size])


def simulate_at(model: DelayedModel, u: ArrayLike, t: ArrayLike) -> FloatArray:
    """Output of ``model`` at uneven sample times t[k] for an input u[k] held from t[k] to
    t[k+1] (a ZOH on the actual stamps), from rest; exact, like :func:`simulate`.

    The delayed input u(t − d) is piecewise constant with its changes at t[j] + d, so the state
    is propagated exactly between the merged instants {t[k]} ∪ {t[j] + d}: over an interval of
    length Δ with input v, x ← e^{AΔ}x + ∫_0^Δ e^{As}ds·B·v (Åström & Wittenmark 1997, section
    2.3, with a varying h). In the modal form of A (distinct poles p_i) that is z_i ← e^{p_iΔ}z_i
    + (e^{p_iΔ} − 1)/p_i·v (Δ·v for p_i = 0); repeated poles use the matrix exponential.

    Args:
        model: the delayed model.
        u: input samples (deviation from rest), held until the next stamp.
        t: strictly increasing sample times, seconds.

    Returns:
        y at each t[k], same length as ``u``.
    """
    from scipy import linalg

    times = np.asarray(t, dtype=float) - float(np.asarray(t, dtype=float)[0])
    inputs = np.asarray(u, dtype=float)
    n = times.size
    num, den = model.rational()
    a_mat, b_vec, c_vec, direct = controller_canonical_form(num, den)
    delay = model.dead_time
    # Interval ends in time order: the plant's input changes at t[j] + d, the outputs are read
    # at t[k]; at a tie the change comes first (it acts on the feed-through only).
    change_times = times + delay
    events = np.concatenate((change_times, times))
    kinds = np.concatenate((np.zeros(n, dtype=int), np.ones(n, dtype=int)))
    order = np.lexsort((kinds, events))
    events, kinds = events[order], kinds[order]
    index = np.concatenate((np.arange(n), np.arange(n)))[order]
    lengths = np.diff(np.concatenate(([0.0], events)))
    # The input over each interval is the one applied at the previous change (0 before the
    # first: the plant rests at u = 0 in deviation variables).
    applied = np.where(kinds == 0, index, -1)
    last = np.maximum.accumulate(np.concatenate(([-1], applied)))[:-1]
    values = np.where(last >= 0, inputs[np.maximum(last, 0)], 0.0)
    latest = np.maximum.accumulate(applied)
    current_after = np.where(latest >= 0, inputs[np.maximum(latest, 0)], 0.0)
    y = np.zeros(n)
    order_n = a_mat.shape[0]
    outputs = kinds == 1
    if order_n == 0:
        y[index[outputs]] = direct * current_after[outputs]
        return y
    poles, vectors = linalg.eig(a_mat)
    distinct = np.linalg.cond(vectors) < 1e8
    if distinct:
        b_modal = np.linalg.solve(vectors, b_vec.astype(complex))
        c_modal = c_vec.astype(complex) @ vectors
        exponent = np.outer(lengths, poles)
        decay = np.exp(exponent)
        small = np.abs(poles) < 1e-300
        safe = np.where(small, 1.0, poles)
        gain = np.where(small, lengths[:, None], (decay - 1.0) / safe) * b_modal
        states = _linear_recurrence(exponent, gain * values[:, None])
        readings = states @ c_modal
        response = readings.real
    else:
        response = _repeated_pole_response(a_mat, b_vec, c_vec, lengths, values)
    y[index[outputs]] = response[outputs] + direct * current_after[outputs]
    return np.asarray(y, dtype=float)


def _linear_recurrence(
    exponent: NDArray[np.complex128], drive: NDArray[np.complex128]
) -> NDArray[np.complex128]:
    """z[j] = e^{exponent[j]}·z[j−1] + drive[j] from z[−1] = 0, column by column, vectorised.

    With L[j] = Σ_{i≤j} exponent[i], z[j] = e^{L[j]}·Σ_{i≤j} e^{−L[i]}·drive[i]: two cumulative
    sums. e^{−L} grows without bound on a long record, so the sums restart in blocks over which
    the fastest mode decays by at most e^{300} (the state carried across), and a single step's
    decay is capped at e^{−200} (1e-87: nothing of the previous state is left anyway).
    """
    rate = np.maximum(exponent.real, -200.0) + 1j * exponent.imag
    total = np.cumsum(rate, axis=0)
    depth = -np.min(total.real, axis=1) if total.shape[1] else np.zeros(total.shape[0])
    block = np.floor(np.maximum(depth, 0.0) / 300.0).astype(int)
    starts = np.flatnonzero(np.diff(np.concatenate(([-1], block))))
    ends = np.append(starts[1:], block.size)
    result = np.empty_like(drive)
    carried = np.zeros(drive.shape[1], dtype=complex)
    for start, end in zip(starts, ends, strict=True):
        local = np.cumsum(rate[start:end], axis=0)
        growth = np.exp(local)
        result[start:end] = growth * (carried + np.cumsum(drive[start:end] / growth, axis=0))
        carried = result[end - 1]
    return result


def _repeated_pole_response(
    a_mat: FloatArray, b_vec: FloatArray, c_row: FloatArray, lengths: FloatArray, values: FloatArray
) -> FloatArray:
    """C·x after each interval for a state matrix without a modal form (a repeated pole).

    For a 2×2 A with the double eigenvalue p, N = A − pI is nilpotent (Cayley–Hamilton), so
    e^{AΔ} = e^{pΔ}(I + NΔ) and ∫_0^Δ e^{As}ds = ((e^{pΔ} − 1)/p)·I + ((e^{pΔ}(pΔ − 1) + 1)/p²)·N,
    vectorised over the intervals; larger matrices take one exponential per interval.
    """
    order = a_mat.shape[0]
    if order == 2:
        p = 0.5 * float(np.trace(a_mat))
        nilpotent = a_mat - p * np.eye(2)
        decay = np.exp(p * lengths)
        if abs(p) > 1e-300:
            first = (decay - 1.0) / p
            second = (decay * (p * lengths - 1.0) + 1.0) / (p * p)
        else:
            first, second = lengths, 0.5 * lengths**2
        phis = decay[:, None, None] * (np.eye(2) + lengths[:, None, None] * nilpotent)
        integrals = first[:, None] * b_vec + second[:, None] * (nilpotent @ b_vec)
    else:
        pairs = [zoh_pair(a_mat, b_vec, float(length)) for length in lengths]
        phis = np.array([phi for phi, _ in pairs])
        integrals = np.array([integral for _, integral in pairs])
    driven = integrals * values[:, None]
    state = np.zeros(order)
    response = np.zeros(lengths.size)
    for j in range(lengths.size):
        state = phis[j] @ state + driven[j]
        response[j] = float(c_row @ state)
    return response
