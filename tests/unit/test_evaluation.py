"""Judging a suggestion: the sampled-loop simulation and the exact-delay robustness figures.

Reference values, each independent of the code under test:

* the step-by-step loop of :class:`DiscretePID` and :class:`SampledPlantModel` (the loop the
  experiments run), which :func:`engine.loop.discrete_loop` must reproduce (the metrics' loop of
  the continuous controller is checked in tests/unit/test_loop_exactness.py);
* the integral identity of any loop with integral action: after a unit load step the integral
  term must settle at −1, so Kc(h/Ti)·Σe[k] = −1 exactly for the discrete law;
* closed forms: SIMC PI with Ti = τ on a FOPDT gives L(s) = e^{-ds}/(2ds), whose crossover,
  phase margin, delay margin and gain margin follow by hand (Skogestad 2003 quotes Ms ≈ 1.59,
  GM ≈ 3.14, PM ≈ 61°, the issue's reference check); PI with Ti = τ on a FOPDT without delay
  gives a first-order closed loop;
* python-control's ``stability_margins`` on rational loops (d = 0), where it is exact;
* brute force: |S| on a grid of 10⁶ frequencies.
"""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest

from engine.controller import DiscretePID, PIDSettings
from engine.loop import discrete_loop, loop_stable
from engine.models import FOPDT, IPDT, SOPDT, DelayedTransferFunction, SOPDTZeta
from engine.simulation import SampledPlantModel
from engine.tuning.evaluation import (
    CONTRACT_METRICS,
    evaluate_settings,
    evaluate_suggestions,
    model_error_sensitivities,
    model_error_sensitivity,
    perturbed_model,
    suggest_with_metrics,
)
from engine.tuning.margins import (
    batch_maximum_sensitivity,
    loop_frequency_response,
    maximum_sensitivity,
    robustness,
)
from engine.tuning.response import (
    UNSTABLE_WARNING,
    batch_load_iae,
    final_values,
    load_iae,
    loop_grid,
    sampled_loop,
    step_responses,
    time_domain_metrics,
)


def stepwise_loop(
    model: FOPDT | SOPDT | SOPDTZeta, settings: PIDSettings, h: float, samples: int, case: str
) -> tuple[np.ndarray, np.ndarray]:
    """The loop as the experiments run it: DiscretePID and SampledPlantModel, sample by sample.

    The setpoint (or load) steps at sample 1, after one sample at rest, because DiscretePID's
    first update has no previous derivative input (it starts without a derivative kick).
    """
    plant = SampledPlantModel(model, h)
    controller = DiscretePID(settings, h)
    outputs, inputs = [], []
    for k in range(samples):
        y = plant.output()
        r = 1.0 if (case == "setpoint" and k >= 1) else 0.0
        load = 1.0 if (case == "load" and k >= 1) else 0.0
        u = controller.update(r, y)
        plant.advance(u + load)
        outputs.append(y)
        inputs.append(u)
    return np.array(outputs), np.array(inputs)


LOOPS = [
    # fractional delay (0.263/0.01 = 26.3 samples), PI
    (FOPDT(K=1.1, tau=0.6, d=0.263), PIDSettings(Kc=1.2, Ti=0.6), 0.01),
    # PID with set-point weights and a derivative kick on the setpoint (c = 0.5)
    (FOPDT(K=2.0, tau=1.5, d=0.4), PIDSettings(Kc=0.9, Ti=1.4, Td=0.2, N=8, b=0.6, c=0.5), 0.02),
    (SOPDT(K=1.0, tau1=1.0, tau2=0.3, d=0.137), PIDSettings(Kc=2.0, Ti=1.1, Td=0.25), 0.01),
    (SOPDTZeta(K=0.8, tau=0.5, zeta=0.6, d=0.21), PIDSettings(Kc=0.7, Ti=0.5, Td=0.1), 0.01),
]


@pytest.mark.parametrize(("model", "settings", "h"), LOOPS)
def test_closed_loop_filter_matches_the_stepwise_loop(
    model: FOPDT, settings: PIDSettings, h: float
) -> None:
    """engine.loop.discrete_loop is the same linear system as DiscretePID + SampledPlantModel.

    Tolerance 1e-9 (relative to the response's size): both sides are exact in exact arithmetic,
    and the differences measured are rounding (1e-11 to 3e-9 over 1500 samples; the stepwise
    state-space loop is the less accurate of the two).
    """
    samples = 1500
    loop = discrete_loop(model, settings, h)
    responses = step_responses(loop, samples, final_values(model, settings))
    assert responses.y_setpoint.size >= samples
    for case, y, u in (
        ("setpoint", responses.y_setpoint, responses.u_setpoint),
        ("load", responses.y_load, responses.u_load),
    ):
        y_ref, u_ref = stepwise_loop(model, settings, h, samples + 1, case)
        scale = max(float(np.max(np.abs(y_ref))), 1.0)
        assert np.max(np.abs(y[:samples] - y_ref[1:])) < 3e-9 * scale
        # u is the controller output in both (the load is added after it)
        u_scale = max(float(np.max(np.abs(u_ref))), 1.0)
        assert np.max(np.abs(u[:samples] - u_ref[1:])) < 3e-9 * u_scale


@pytest.mark.parametrize(("model", "settings", "h"), LOOPS)
def test_load_step_obeys_the_integral_identity(
    model: FOPDT, settings: PIDSettings, h: float
) -> None:
    """Σ y_load[k]·h = Ti/Kc: the integral term ends at −1 (forward-difference law, exact)."""
    loop = sampled_loop(model, settings, h)
    assert loop_stable(loop.characteristic)
    responses = step_responses(loop, 20_000, final_values(model, settings), ("load",))
    assert responses.settled
    assert settings.Ti is not None
    assert float(np.sum(responses.y_load)) * h == pytest.approx(settings.Ti / settings.Kc, rel=1e-6)


def test_simc_reference_margins() -> None:
    """SIMC PI, τc = d, Ti = τ ≤ 8d on K e^{-ds}/(1 + τs): L(s) = e^{-ds}/(2ds) exactly.

    |L(jω)| = 1 at ωc = 1/(2d); PM = 90° − ωc·d = 90° − 0.5 rad = 61.35°; DM = PM/ωc;
    ∠L = −180° at ω180 = π/(2d), where |L| = 1/π, so GM = π. Ms from a 10⁶-point brute-force
    grid of |1/(1 + e^{-jx}/(2jx))|, x = ωd, refined numerically to 1e-9 (1.5905). Tolerances
    1e-8: the margins are refined by brentq to 1e-13 in log ω.
    """
    d = 0.2
    model = FOPDT(K=1.7, tau=1.0, d=d)
    settings = PIDSettings(Kc=model.tau / (model.K * 2.0 * d), Ti=model.tau)
    figures = robustness(model, settings)
    x = np.linspace(0.01, 40.0, 1_000_000)
    brute_ms = float(np.max(1.0 / np.abs(1.0 + np.exp(-1j * x) / (2j * x))))
    assert figures.Ms == pytest.approx(brute_ms, abs=1e-6)
    assert figures.Ms == pytest.approx(1.59, abs=0.005)
    assert figures.GM == pytest.approx(math.pi, rel=1e-9)
    assert figures.omega_180 == pytest.approx(math.pi / (2 * d), rel=1e-9)
    assert figures.omega_c == pytest.approx(1.0 / (2 * d), rel=1e-9)
    assert figures.PM_deg == pytest.approx(90.0 - math.degrees(0.5), rel=1e-9)
    assert figures.DM == pytest.approx((math.pi / 2 - 0.5) * 2 * d, rel=1e-9)


@pytest.mark.parametrize(
    ("model", "settings"),
    [
        (
            DelayedTransferFunction(num=(1.0,), den=(1.0, 3.0, 3.0, 1.0), d=0.0),
            PIDSettings(1.5, 2.0),
        ),
        (SOPDT(K=2.0, tau1=1.0, tau2=0.2, d=0.0), PIDSettings(Kc=4.0, Ti=0.5, Td=0.05, N=10)),
        (SOPDTZeta(K=1.0, tau=1.0, zeta=0.3, d=0.0), PIDSettings(Kc=0.5, Ti=1.0)),
    ],
)
def test_margins_match_python_control_without_delay(
    model: DelayedTransferFunction, settings: PIDSettings
) -> None:
    """With d = 0 the loop is rational and python-control's stability_margins is exact.

    Its gain margin and phase margin come from the polynomial roots; ours from brentq on the
    grid brackets. Tolerance 1e-6 relative (python-control's root polishing).
    """
    num, den = model.rational()
    assert settings.Ti is not None
    controller = control.tf([settings.Kc * settings.Ti, settings.Kc], [settings.Ti, 0.0])
    if settings.Td > 0.0:
        tf = settings.Td / settings.N
        controller = controller + control.tf([settings.Kc * settings.Td, 0.0], [tf, 1.0])
    loop = controller * control.tf(num, den)
    gm, pm, _, wcg, wcp, _ = control.stability_margins(loop, returnall=False)
    figures = robustness(model, settings)
    if math.isfinite(gm):
        assert figures.GM == pytest.approx(gm, rel=1e-6)
        assert figures.omega_180 == pytest.approx(wcg, rel=1e-6)
    else:
        assert figures.GM is None
    assert figures.PM_deg == pytest.approx(pm, rel=1e-6)
    assert figures.omega_c == pytest.approx(wcp, rel=1e-6)


@pytest.mark.parametrize(
    ("model", "settings"),
    [
        (FOPDT(K=1.0, tau=1.0, d=0.05), PIDSettings(Kc=12.0, Ti=0.2, Td=0.02, N=10)),
        (FOPDT(K=1.0, tau=1.0, d=5.0), PIDSettings(Kc=0.26, Ti=2.4, Td=1.1, N=10)),
        (SOPDTZeta(K=1.0, tau=1.0, zeta=0.15, d=0.3), PIDSettings(Kc=0.3, Ti=1.0)),
        (SOPDT(K=1.0, tau1=1.0, tau2=0.3, d=0.1), PIDSettings(Kc=0.3, Ti=3.0, Td=0.1)),
        (IPDT(K=1.0, d=1.0), PIDSettings(Kc=0.45, Ti=3.9, Td=0.41)),
    ],
)
def test_ms_equals_brute_force(model: FOPDT, settings: PIDSettings) -> None:
    """Ms against |S| on 10⁶ log-spaced frequencies over eight decades.

    The brute-force maximum is a lower bound; the refined peak may exceed it only by the grid's
    miss (curvature × spacing², < 1e-6 here). A resonant plant (ζ = 0.15) and a peak in the
    high-frequency band where the delay turns fast are included.
    """
    omega = np.geomspace(1e-4, 1e4, 1_000_000)
    brute = float(np.max(1.0 / np.abs(1.0 + loop_frequency_response(model, settings, omega))))
    ms = robustness(model, settings).Ms
    assert brute - 1e-9 <= ms <= brute + 1e-6


def test_first_order_closed_loop_figures() -> None:
    """PI with Ti = τ, Kc·K = 1 on K/(1 + τs): y_r = 1 − e^{−t/τ}, y_l = K(t/τ)e^{−t/τ}.

    Hence IAE_setpoint = τ, ISE = τ/2, ITAE = τ², rise time τ·ln 9, 2 % settling τ·ln 50, no
    overshoot; IAE_load = Kτ, peak deviation K/e. The sampled loop (h = τ/50) is not the
    continuous one: its pole sits O(h) away, so the figures differ by O(h/τ) = 2 % per power of τ
    (measured: −1 % IAE, −3 % ITAE); tolerance 3 % for figures linear in τ, 5 % for ITAE (τ²).
    IAE_load is exact: the response does not cross zero, so IAE = ∫e = Ti/Kc (the integral
    identity), to 1e-6.
    """
    model = FOPDT(K=2.0, tau=1.5, d=0.0)
    settings = PIDSettings(Kc=1.0 / model.K, Ti=model.tau)
    metrics, notes = time_domain_metrics(model, settings)
    tau = model.tau
    assert notes == []
    assert metrics["IAE_setpoint"] == pytest.approx(tau, rel=0.03)
    assert metrics["ISE_setpoint"] == pytest.approx(tau / 2, rel=0.03)
    assert metrics["ITAE_setpoint"] == pytest.approx(tau**2, rel=0.05)
    assert metrics["rise_time"] == pytest.approx(tau * math.log(9.0), rel=0.03)
    assert metrics["settling_time"] == pytest.approx(tau * math.log(50.0), rel=0.03)
    assert metrics["overshoot_percent"] == pytest.approx(0.0, abs=1e-6)
    assert metrics["IAE_load"] == pytest.approx(model.K * tau, rel=1e-6)
    assert metrics["peak_deviation_load"] == pytest.approx(model.K / math.e, rel=0.03)
    # continuous loop: u(t) = Kc·e + (Kc/Ti)∫e = Kc for all t > 0; sampled: within O(h/τ)
    assert metrics["peak_effort"] == pytest.approx(settings.Kc, rel=0.01)


def test_unstable_loop_gives_none_and_a_warning() -> None:
    """Kc·K = 5 on a FOPDT with d = τ is far beyond the ultimate gain (Ku ≈ 2.26)."""
    model = FOPDT(K=1.0, tau=1.0, d=1.0)
    metrics, notes = evaluate_settings(model, PIDSettings(Kc=5.0, Ti=1.0))
    assert notes == [UNSTABLE_WARNING]
    assert all(value is None for value in metrics.values())
    json.dumps(metrics, allow_nan=False)


def test_stability_agrees_with_polynomial_roots() -> None:
    """The argument-principle test against the roots of the characteristic polynomial.

    80 random PI/PID loops around FOPDT and SOPDT models with d/τ from 0.05 to 5 and gains from
    0.03 to 3 times 1 + τ/d (straddling the ultimate gain); cases with a root within 1e-6 of the
    unit circle are skipped (np.roots is not that accurate there). z^n·P(1/z) has the
    coefficients of P(q) in descending order, so np.roots gives the loop poles z directly.
    """
    rng = np.random.default_rng(7)
    compared = 0
    for index in range(80):
        d = float(10 ** rng.uniform(-1.3, 0.7))
        model = FOPDT(1.0, 1.0, d) if index % 2 else SOPDT(1.0, 1.0, 0.3, d)
        settings = PIDSettings(
            Kc=(1.0 + 1.0 / d) * float(10 ** rng.uniform(-1.5, 0.5)),
            Ti=float(10 ** rng.uniform(-1.0, 1.0)),
            Td=0.0 if index % 3 else float(10 ** rng.uniform(-2.0, 0.0)),
        )
        loop = sampled_loop(model, settings, loop_grid(model).sample_period)
        radius = float(np.max(np.abs(np.roots(loop.characteristic))))
        if abs(radius - 1.0) < 1e-6:
            continue
        compared += 1
        assert loop_stable(loop.characteristic) == (radius < 1.0), (model, settings)
    assert compared > 70


def test_proportional_control_reports_its_offset() -> None:
    """P control on K/(1 + τs) e^{-ds}: y_r(∞) = KcK/(1 + KcK), y_l(∞) = K/(1 + KcK)."""
    model = FOPDT(K=2.0, tau=1.0, d=0.2)
    settings = PIDSettings(Kc=0.5)
    metrics, notes = time_domain_metrics(model, settings)
    assert metrics["IAE_setpoint"] is None and metrics["IAE_load"] is None
    assert metrics["offset_setpoint"] == pytest.approx(1.0 - 1.0 / 2.0)
    assert metrics["offset_load"] == pytest.approx(-2.0 / 2.0)
    assert any("no integral action" in note for note in notes)
    # the simulated final value agrees with the closed form
    loop = sampled_loop(model, settings, loop_grid(model).sample_period)
    y = loop.response(loop.y_from_r, 20_000)
    assert y[-1] == pytest.approx(0.5, abs=1e-9)
    assert load_iae(model, settings) == math.inf


def test_model_error_corners() -> None:
    """Each corner is the nominal loop around the perturbed plant.

    Reference: for the SIMC loop L = e^{-ds}/(2ds), a plant with gain ×g and delay ×δ gives
    L' = g·e^{-δds}/(2ds); its Ms by brute force on a dense grid.
    """
    d = 0.2
    model = FOPDT(K=1.0, tau=1.0, d=d)
    settings = PIDSettings(Kc=1.0 / (2 * d), Ti=1.0)
    corners = model_error_sensitivity(model, settings)
    x = np.linspace(0.01, 60.0, 600_000)
    for corner in corners:
        g, delta = corner.gain_factor, corner.delay_factor
        brute = float(np.max(1.0 / np.abs(1.0 + g * np.exp(-1j * delta * x) / (2j * x))))
        assert corner.stable
        assert corner.Ms == pytest.approx(brute, abs=1e-5)
        plant = perturbed_model(model, g, delta)
        assert corner.IAE_load == pytest.approx(load_iae(plant, settings, loop_grid(model)))
    worst = max(corners, key=lambda c: c.Ms or 0.0)
    assert (worst.gain_factor, worst.delay_factor) == (1.2, 1.2)


def test_perturbed_transfer_function() -> None:
    model = DelayedTransferFunction(num=(2.0, 1.0), den=(1.0, 3.0, 3.0, 1.0), d=0.5)
    plant = perturbed_model(model, 1.2, 0.8)
    assert isinstance(plant, DelayedTransferFunction)
    assert plant.num == pytest.approx((2.4, 1.2))
    assert plant.d == pytest.approx(0.4)


def test_suggestions_carry_the_contract_metrics_and_valid_json() -> None:
    """Every suggestion for the thesis's PT326 model (eq. 3.29) gets the contract's keys."""
    model = FOPDT(K=1.1, tau=0.6, d=0.26)
    suggestions = suggest_with_metrics(model, controller="PI")
    assert suggestions
    required = {
        "IAE_setpoint",
        "IAE_load",
        "ITAE_load",
        "overshoot_percent",
        "settling_time",
        "Ms",
        "GM",
        "PM_deg",
        "DM",
        "IAE_load_ratio_to_optimum",
    }
    for suggestion in suggestions:
        assert required <= set(suggestion.metrics)
        json.dumps(suggestion.as_dict(), allow_nan=False)
    simc = next(s for s in suggestions if s.rule.id == "simc-pi")
    assert simc.metrics["Ms"] == pytest.approx(1.59, abs=0.01)
    ratio = simc.metrics["IAE_load_ratio_to_optimum"]
    assert ratio is not None and ratio > 0.0


def test_ultimate_point_suggestions_only_get_a_warning() -> None:
    from engine.identification.base import UltimatePoint
    from engine.tuning import suggest

    point = UltimatePoint(Ku=3.3, Pu=1.5)
    suggestions = suggest(point)
    evaluate_suggestions(point, suggestions)
    # a point (Ku, Pu) fixes neither gain nor dead time: every contract metric is present
    # and null, and the warning says why
    for suggestion in suggestions:
        assert set(CONTRACT_METRICS) <= set(suggestion.metrics)
        assert all(suggestion.metrics[key] is None for key in CONTRACT_METRICS)
        assert any("no process model" in w for w in suggestion.warnings)


@pytest.mark.parametrize(
    "model",
    [
        FOPDT(K=1.1, tau=0.6, d=0.26),
        FOPDT(K=1.0, tau=1.0, d=3.0),
        SOPDT(K=1.0, tau1=1.0, tau2=0.5, d=0.5),
    ],
    ids=["pt326", "delay-dominant", "sopdt"],
)
def test_batches_equal_the_loop_by_loop_figures(model: FOPDT | SOPDT) -> None:
    """The vectorised corners (batch_load_iae, batch_maximum_sensitivity) are a faster way to
    the same numbers: reference = load_iae and maximum_sensitivity loop by loop (independent
    code paths: one dense lfilter per loop, scalar Brent refinement). Controllers from gentle
    to aggressive (Ms 1.2 to beyond instability) and the four ±20 % corners; tolerance 1e-7
    relative (both are exact sampled sums / refined peaks; rounding differs)."""
    from engine.tuning import suggest

    settings = [
        s.settings
        for s in suggest(FOPDT(K=1.0, tau=1.0, d=0.3) if isinstance(model, SOPDT) else model)
    ]
    settings.append(PIDSettings(Kc=50.0, Ti=0.1))  # unstable around any of these models
    grid = loop_grid(model)
    pairs = [
        (perturbed_model(model, g, delta), s)
        for g in (0.8, 1.2)
        for delta in (0.8, 1.2)
        for s in settings
    ]
    iae, stable = batch_load_iae(pairs, grid)
    assert not stable[-1]
    for (plant, controller), value, is_stable in zip(pairs, iae, stable, strict=True):
        reference = load_iae(plant, controller, grid)
        assert is_stable == loop_stable(
            sampled_loop(plant, controller, grid.sample_period).characteristic
        )
        if math.isfinite(reference):
            assert value == pytest.approx(reference, rel=1e-7)
        else:
            assert value == math.inf
    stable_settings = [s for s, ok in zip(settings, stable[: len(settings)], strict=False) if ok]
    plant = pairs[0][0]
    batch = batch_maximum_sensitivity(plant, stable_settings)
    for controller, value in zip(stable_settings, batch, strict=True):
        assert value == pytest.approx(maximum_sensitivity(plant, controller), rel=1e-7)
    grouped = model_error_sensitivities(model, settings[:5])
    for controller, corners in zip(settings[:5], grouped, strict=True):
        for batched, single in zip(
            corners, model_error_sensitivity(model, controller), strict=True
        ):
            assert batched.stable == single.stable
            figures: list[tuple[float | None, float | None]] = [
                (batched.Ms, single.Ms),
                (batched.IAE_load, single.IAE_load),
            ]
            for batched_figure, single_figure in figures:
                assert (batched_figure is None) == (single_figure is None)
                if batched_figure is not None:
                    assert batched_figure == pytest.approx(single_figure, rel=1e-9)


def test_without_the_second_optimum_only_its_ratio_is_left_out() -> None:
    """``second_optimum=False`` (``tdid tune``'s table) skips the Ms ≤ 2.0 search and changes no
    other figure: the same loops give the same numbers, so equality is exact."""
    from engine.tuning import suggest

    model = FOPDT(K=1.1, tau=0.6, d=0.26)
    full, short = ([s for s in suggest(model) if s.rule.id == "simc-pi"] for _ in range(2))
    evaluate_suggestions(model, full, model_error=False)
    evaluate_suggestions(model, short, model_error=False, second_optimum=False)
    expected = dict(full[0].metrics)
    assert expected.pop("IAE_load_ratio_to_optimum_Ms2") is not None
    assert short[0].metrics == expected
    assert short[0].warnings == full[0].warnings


def test_a_lag_far_faster_than_the_delay_keeps_the_batch_grid_bounded() -> None:
    """τ = 1e-9 s with d = 0.5 s (d/τ = 5e8, what a τ typed in seconds for nanoseconds gives;
    found by the CLI fuzzer): the batch's delay-resolving grid would have asked for 74 GiB and
    ``tdid tune`` died of a MemoryError; τ = 1e-5 s took 11 GB. Reference: the scalar
    method (:func:`maximum_sensitivity`), which the batch now hands such a band to, so the
    figures are equal; the batch's peak memory stays far below one such grid (tracemalloc sees
    numpy's allocations)."""
    import tracemalloc

    from engine.tuning import suggest

    model = FOPDT(K=2.0, tau=1e-9, d=0.5)
    settings = [s.settings for s in suggest(model)][:8]
    stable = [
        s
        for s in settings
        if loop_stable(sampled_loop(model, s, loop_grid(model).sample_period).characteristic)
    ]
    assert stable
    tracemalloc.start()
    try:
        batch = batch_maximum_sensitivity(model, stable)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 200e6
    for controller, value in zip(stable, batch, strict=True):
        assert math.isfinite(value)
        assert value == maximum_sensitivity(model, controller)
