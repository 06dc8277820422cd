"""The prior model a test is planned from, and the time scales read off it.

Every default of an experiment (step size, pulse width, relay amplitude, controller gains,
frequencies, duration, sample period) needs a rough idea of the process before it is
identified: its gain, dead time and lag. The thesis does exactly this in section 3.3.1.2 (Kealy
2003): it takes a "representative result" of the open-loop tests, G = 1.1e^{−0.26s}/(1 + 0.6s)
(eq. 3.29), as the "starting values" to tune the PI controller of the closed-loop test. When
the operator has no model yet, :func:`default_prior` gives one:

* the PT326 (simulated preset, or the real trainer through its DCON driver with output in V):
  eq. 3.29;
* a simulated model plant (``fopdt:...``, ``sopdt:...``): the model its spec names, since that is
  the plant the operator typed;
* a driver that publishes one in ``PlantInfo.extra["nominal_model"]`` (a model dict);
* the TCLab: a rough FOPDT of its published heat model (heater lag ≈ 17 s, sensor lag 140 s);
* anything else, a generic FOPDT: K = 1 (flagged as unknown), τ = 50 nominal sample periods,
  d = 0.4τ (the PT326's d/τ, a lag-dominant but clearly delayed process). Its gain is never used
  to size a step: the step is then a fraction of the input range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from engine.errors import TdidValueError
from engine.models import (
    FOPDT,
    IPDT,
    DelayedModel,
    frequency_response,
    model_from_dict,
    steady_state_gain,
)
from engine.plant import PlantInfo
from engine.simulation import simulate
from engine.specs import MODEL_KEYS, model_from_spec, parse_spec


class PlanningError(TdidValueError):
    """An experiment cannot be planned from what is known (e.g. a sweep of an integrating model)."""


#: The PT326 starting values of Kealy 2003, eq. (3.29): K = 1.1 V/V, τ = 0.6 s, d = 0.26 s.
PT326_PRIOR = FOPDT(K=1.1, tau=0.6, d=0.26)
#: A rough TCLab prior (°C per % heater, seconds): the emulated heat model has a heater lag of
#: 1/(1/20 + 1/100) ≈ 17 s in series with a 140 s sensor lag, whose FOPDT reduction (half rule)
#: is τ ≈ 148 s, d ≈ 9 s; the real board is usually quoted a little slower, so round up.
TCLAB_PRIOR = FOPDT(K=0.8, tau=160.0, d=15.0)
#: Generic prior: τ in nominal sample periods and d/τ.
GENERIC_TAU_PERIODS = 50.0
GENERIC_DELAY_RATIO = 0.4
#: Keys a simulated model plant accepts besides its model's (drivers.simulated.COMMON_KEYS; the
#: engine does not import drivers, so the list is repeated here).
_PLANT_KEYS = ("noise", "seed", "umin", "umax", "y0", "u0")


@dataclass(frozen=True)
class Prior:
    """A prior process model and how much of it can be trusted.

    Attributes:
        model: the model (deviation variables, plant units).
        source: where it came from, one sentence for the operator.
        gain_known: False when the gain is a placeholder (then steps are sized from the input
            range, not from a target signal-to-noise ratio).
    """

    model: DelayedModel
    source: str
    gain_known: bool = True

    def as_dict(self) -> dict[str, Any]:
        return {"model": self.model.as_dict(), "source": self.source, "gain_known": self.gain_known}


def default_prior(info: PlantInfo) -> Prior:
    """The prior model to plan a first test on ``info``'s plant when none is given.

    See the module docstring for the order of the sources.
    """
    try:
        spec = parse_spec(info.spec) if info.spec else None
    except TdidValueError:
        spec = None
    kind = spec.kind if spec is not None else ""
    volts = info.output_unit == "V" and info.input_unit == "V"
    if info.driver == "simulated" and kind == "pt326" and spec is not None:
        model = FOPDT(
            K=spec.number("K", PT326_PRIOR.K),
            tau=spec.number("tau", PT326_PRIOR.tau),
            d=spec.number("d", PT326_PRIOR.d),
        )
        return Prior(model, "PT326 starting values (Kealy 2003, eq. 3.29)")
    if info.driver == "simulated" and kind in MODEL_KEYS and spec is not None:
        try:
            return Prior(
                model_from_spec(spec, extra_keys=_PLANT_KEYS), "the simulated plant's own model"
            )
        except TdidValueError:
            pass
    nominal = info.extra.get("nominal_model")
    if isinstance(nominal, dict):
        try:
            return Prior(model_from_dict(nominal), f"the {info.driver} driver's nominal model")
        except (TdidValueError, KeyError, TypeError, ValueError):
            pass
    if info.driver.startswith("pt326"):
        source = "PT326 starting values (Kealy 2003, eq. 3.29)"
        if volts:
            return Prior(PT326_PRIOR, source)
        return Prior(PT326_PRIOR, source + "; gain unknown in " + info.output_unit, False)
    if info.driver == "tclab":
        return Prior(TCLAB_PRIOR, "rough TCLab heat-model FOPDT (τ ≈ 160 s, d ≈ 15 s)")
    tau = GENERIC_TAU_PERIODS * info.nominal_sample_period
    model = FOPDT(K=1.0, tau=tau, d=GENERIC_DELAY_RATIO * tau)
    return Prior(
        model,
        f"generic prior (τ = {GENERIC_TAU_PERIODS:g} nominal sample periods = {tau:.3g} s, "
        f"d = {GENERIC_DELAY_RATIO:g}τ, gain unknown)",
        gain_known=False,
    )


def as_prior(prior: Prior | DelayedModel | None, info: PlantInfo) -> Prior:
    """``prior`` as a :class:`Prior` (a bare model counts as known), or the default."""
    if prior is None:
        return default_prior(info)
    if isinstance(prior, Prior):
        return prior
    return Prior(prior, "the operator's prior model")


@dataclass(frozen=True)
class TimeScales:
    """Time scales of a prior model, seconds.

    Attributes:
        gain: static gain G(0) (``inf`` for an integrating model).
        dead_time: d.
        lag: residence time minus dead time (T_ar − d; τ for a FOPDT, τ1 + τ2 for a SOPDT,
            2ζτ for an underdamped SOPDT); for an integrating model, the lag of its rational part
            without the integrator (0 for an IPDT).
        residence: T_ar = d + lag (τ + d for a FOPDT): the mean time of the impulse response.
        settling: time the step response needs to stay within 2 % of its final value
            (``inf`` for an integrating model).
        ultimate_gain: Ku, the gain of a P controller at the stability limit (None when the
            phase never reaches −180°).
        ultimate_frequency: ωu in rad/s, the phase-crossover frequency (None likewise).
        integrating: the model has a pole at s = 0.
    """

    gain: float
    dead_time: float
    lag: float
    residence: float
    settling: float
    ultimate_gain: float | None
    ultimate_frequency: float | None
    integrating: bool

    @property
    def lag_or_delay(self) -> float:
        """The dominant time scale for sampling and pulse widths: the lag, else the dead time."""
        if self.lag > 0.0:
            return self.lag
        return self.dead_time if self.dead_time > 0.0 else 1.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "gain": self.gain,
            "dead_time": self.dead_time,
            "lag": self.lag,
            "residence": self.residence,
            "settling": self.settling,
            "ultimate_gain": self.ultimate_gain,
            "ultimate_frequency": self.ultimate_frequency,
            "integrating": self.integrating,
        }


def _lag(model: DelayedModel) -> tuple[float, bool]:
    """(−G'(0)/G(0) of the rational part, integrating?) from the polynomial coefficients.

    With N(s) = n0 + n1 s + ..., D(s) = d0 + d1 s + ... (ascending), −G'(0)/G(0) = d1/d0 − n1/n0:
    the sum of the time constants minus those of the zeros. An integrator (d0 = 0) is divided
    out first.
    """
    num, den = (np.trim_zeros(np.asarray(p, dtype=float), "f") for p in model.rational())
    integrating = bool(den[-1] == 0.0)
    if integrating:
        den = den[:-1]
    n0, n1 = float(num[-1]), float(num[-2]) if num.size > 1 else 0.0
    d0, d1 = float(den[-1]), float(den[-2]) if den.size > 1 else 0.0
    return d1 / d0 - n1 / n0, integrating


def phase_crossover(model: DelayedModel) -> tuple[float, float] | None:
    """(ωu rad/s, Ku) where the phase of G(jω) first reaches −180°, or None.

    The phase is unwrapped over a log grid from 1e-4 to 1e3 times 1/T_ar, then the crossing is
    refined by ``brentq`` on the unwrapped phase.
    """
    from scipy import optimize

    lag, _ = _lag(model)
    scale = max(lag + model.dead_time, 1e-9)
    grid = np.logspace(-4, 3, 1400) / scale
    # A reverse-acting process (negative gain) is controlled with a negative Kc: its crossover
    # is that of −G.
    sign = _gain_sign(model)

    def response(w: np.ndarray[Any, Any]) -> np.ndarray[Any, Any]:
        return sign * frequency_response(model, w)

    phase = np.unwrap(np.angle(response(grid)))
    phase -= 2.0 * np.pi * np.round(phase[0] / (2.0 * np.pi))  # start near 0 (or −π/2)
    below = np.flatnonzero(phase <= -np.pi)
    if below.size == 0 or below[0] == 0:
        return None
    k = int(below[0])

    def excess(w: float) -> float:
        local = np.unwrap(np.angle(response(np.array([grid[k - 1], w]))))
        offset = local[0] - phase[k - 1]
        return float(local[1] - offset + np.pi)

    omega = float(optimize.brentq(excess, grid[k - 1], grid[k], xtol=1e-12, rtol=1e-10))
    magnitude = float(abs(frequency_response(model, np.array([omega]))[0]))
    return omega, sign / magnitude


def _gain_sign(model: DelayedModel) -> float:
    """+1 for a direct-acting process, −1 for a reverse-acting one (the sign of its gain)."""
    num, den = (np.trim_zeros(np.asarray(p, dtype=float), "b") for p in model.rational())
    return float(np.sign(num[-1]) * np.sign(den[-1]))


def time_scales(model: DelayedModel) -> TimeScales:
    """Gain, dead time, lag, residence time, 2 % settling time and ultimate point of ``model``."""
    lag, integrating = _lag(model)
    d = model.dead_time
    gain = steady_state_gain(model)
    crossover = phase_crossover(model)
    settling = math.inf
    if not integrating:
        # Step response sampled at T_ar/200 over 40·T_ar (long enough for ζ down to ~0.05).
        residence = max(lag + d, 1e-9)
        h = residence / 200.0
        horizon = max(40.0 * residence, d + 40.0 * max(lag, h))
        y = simulate(model, np.ones(int(horizon / h) + 1), h)
        outside = np.flatnonzero(np.abs(y - gain) > 0.02 * abs(gain))
        settling = float((outside[-1] + 1) * h) if outside.size else 0.0
    if isinstance(model, IPDT):
        lag = 0.0
    return TimeScales(
        gain=gain,
        dead_time=d,
        lag=max(lag, 0.0),
        residence=max(lag, 0.0) + d,
        settling=settling,
        ultimate_gain=None if crossover is None else crossover[1],
        ultimate_frequency=None if crossover is None else crossover[0],
        integrating=integrating,
    )
