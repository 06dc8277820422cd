"""Judging a PI/PID suggestion: every figure of its loop around the model, and the ranking.

Each suggestion gets the time-domain figures of :mod:`engine.tuning.response` (the continuous
controller around the model with its exact dead time), the robustness figures of
:mod:`engine.tuning.margins` (Ms, GM, PM, DM), the load IAE as a ratio to the best PI/PID with
Ms ≤ 1.4 and ≤ 2.0 (:mod:`engine.tuning.optimum`), and the worst IAE and Ms when the plant's
gain and dead time are ±20 % off the model (:func:`model_error_sensitivity`). The corners of
all suggestions are judged in one batch (:func:`model_error_sensitivities`: the sparse
closed-loop recursion advanced for every loop at once, and one vectorised frequency sweep per
perturbed plant for Ms), with the same figures as loop by loop to ~1e-9. Note that with
integral action the integrated error of a unit load step is Ti/Kc whatever the plant, so the
load IAE changes with model error only through the oscillation it adds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from engine.controller import PIDSettings
from engine.errors import TuningError
from engine.identification.base import UltimatePoint
from engine.loop import loop_stable
from engine.models import FOPDT, IPDT, SOPDT, DelayedModel, DelayedTransferFunction, SOPDTZeta
from engine.tuning import TuningReport, rank_suggestions, suggest, tuning_report
from engine.tuning.base import Suggestion, TuningInput
from engine.tuning.margins import _FrequencyAnalysis, batch_maximum_sensitivity, robustness
from engine.tuning.optimum import DEFAULT_FILTER_N, optimal_controller
from engine.tuning.response import (
    UNSTABLE_WARNING,
    LoopGrid,
    batch_load_iae,
    final_values,
    loop_grid,
    sampled_loop,
    step_responses,
    time_domain_metrics,
)

#: The ±20 % model-error corners of :func:`model_error_sensitivity` (gain factor, delay factor).
DEFAULT_ERROR_CORNERS: tuple[tuple[float, float], ...] = (
    (0.8, 0.8),
    (0.8, 1.2),
    (1.2, 0.8),
    (1.2, 1.2),
)


# --------------------------------------------------------------------------------------------
# All figures for one controller, and robustness to model error
# --------------------------------------------------------------------------------------------


def evaluate_settings(
    model: DelayedModel, settings: PIDSettings
) -> tuple[dict[str, float | None], list[str]]:
    """Every figure of the contract's ``metrics`` except the ratio to the optimum.

    Returns:
        (metrics, warnings); for an unstable loop every metric is None and the warning says
        "closed loop unstable".
    """
    metrics, notes = time_domain_metrics(model, settings)
    for key in ("Ms", "omega_Ms", "GM", "omega_180", "PM_deg", "omega_c", "DM"):
        metrics[key] = None
    if UNSTABLE_WARNING in notes:
        return metrics, notes
    figures = robustness(model, settings)
    metrics.update(
        Ms=figures.Ms,
        omega_Ms=figures.omega_Ms,
        GM=figures.GM,
        omega_180=figures.omega_180,
        PM_deg=figures.PM_deg,
        omega_c=figures.omega_c,
        DM=figures.DM,
    )
    if figures.GM is None:
        notes.append("the loop never crosses the negative real axis: the gain margin is unbounded")
    if figures.PM_deg is None:
        notes.append(
            "|L| < 1 at every frequency: no gain crossover, so the phase and delay margins are "
            "unbounded"
        )
    return metrics, notes


def perturbed_model(model: DelayedModel, gain_factor: float, delay_factor: float) -> DelayedModel:
    """``model`` with its gain multiplied by ``gain_factor`` and its dead time by ``delay_factor``.

    Raises:
        TuningError: a factor is not positive and finite.
    """
    if not (gain_factor > 0.0 and delay_factor > 0.0) or not math.isfinite(
        gain_factor * delay_factor
    ):
        raise TuningError("model-error factors must be positive finite numbers")
    d = model.dead_time * delay_factor
    if isinstance(model, FOPDT | SOPDT | SOPDTZeta | IPDT):
        return replace(model, K=model.K * gain_factor, d=d)
    num, den = model.rational()
    return DelayedTransferFunction(
        num=tuple(float(v) for v in num * gain_factor), den=tuple(float(v) for v in den), d=d
    )


@dataclass(frozen=True)
class ModelErrorCorner:
    """The loop of the nominal controller around a plant that is off the model.

    Attributes:
        gain_factor: plant gain / model gain.
        delay_factor: plant dead time / model dead time.
        IAE_load: load-step IAE (None if the loop is unstable or leaves an offset).
        Ms: maximum sensitivity (None if unstable).
        stable: whether the loop is stable.
    """

    gain_factor: float
    delay_factor: float
    IAE_load: float | None
    Ms: float | None
    stable: bool

    def as_dict(self) -> dict[str, Any]:
        return {
            "gain_factor": self.gain_factor,
            "delay_factor": self.delay_factor,
            "IAE_load": self.IAE_load,
            "Ms": self.Ms,
            "stable": self.stable,
        }


def _iae_and_ms(model: DelayedModel, settings: PIDSettings, grid: LoopGrid) -> tuple[float, float]:
    """(load IAE, Ms) with one stability check; (inf, inf) when unstable, IAE inf on offset."""
    loop = sampled_loop(model, settings, grid.sample_period)
    if not loop_stable(loop.characteristic):
        return math.inf, math.inf
    analysis = _FrequencyAnalysis(model, settings)
    ms = analysis.maximum_sensitivity(analysis.negative_real_crossings())[0]
    finals = final_values(model, settings)
    if finals[1] != 0.0:
        return math.inf, ms
    responses = step_responses(loop, grid.samples, finals, responses=("load",))
    return float(np.trapezoid(np.abs(responses.y_load), responses.t)), ms


def model_error_sensitivity(
    model: DelayedModel,
    settings: PIDSettings,
    corners: Sequence[tuple[float, float]] = DEFAULT_ERROR_CORNERS,
) -> list[ModelErrorCorner]:
    """How the load IAE and Ms change when the plant's gain and dead time are off the model.

    The controller stays the one tuned for ``model``; each corner is simulated on the nominal
    model's grid so the IAE values compare directly with the nominal one.

    Args:
        model: the model the controller was tuned for.
        settings: the controller.
        corners: (gain factor, delay factor) pairs, default the four ±20 % corners.
    """
    return model_error_sensitivities(model, [settings], corners)[0]


def model_error_sensitivities(
    model: DelayedModel,
    settings: Sequence[PIDSettings],
    corners: Sequence[tuple[float, float]] = DEFAULT_ERROR_CORNERS,
) -> list[list[ModelErrorCorner]]:
    """:func:`model_error_sensitivity` for many controllers at once (one list per controller).

    All the corner loops are simulated together (:func:`batch_load_iae`) and their Ms found per
    perturbed plant with one vectorised frequency sweep (:func:`batch_maximum_sensitivity`):
    the same figures as the loop-by-loop computation (``_iae_and_ms``), several times faster.
    """
    grid = loop_grid(model)
    plants = [perturbed_model(model, gain, delay) for gain, delay in corners]
    count = len(settings)
    pairs = [(plant, controller) for plant in plants for controller in settings]
    iae, stable = batch_load_iae(pairs, grid)
    ms = np.full(len(pairs), math.inf)
    for position, plant in enumerate(plants):
        offset = position * count
        rows = [offset + i for i in range(count) if stable[offset + i]]
        if rows:
            ms[rows] = batch_maximum_sensitivity(plant, [settings[r - offset] for r in rows])
    results: list[list[ModelErrorCorner]] = [[] for _ in settings]
    for position, (gain_factor, delay_factor) in enumerate(corners):
        for i in range(count):
            row = position * count + i
            results[i].append(
                ModelErrorCorner(
                    gain_factor=gain_factor,
                    delay_factor=delay_factor,
                    IAE_load=float(iae[row]) if math.isfinite(iae[row]) else None,
                    Ms=float(ms[row]) if stable[row] else None,
                    stable=bool(stable[row]),
                )
            )
    return results


def robustness_summary(corners: Sequence[ModelErrorCorner]) -> dict[str, float | None]:
    """Worst case over the corners, as flat metrics for ``Suggestion.metrics``."""
    unstable = sum(1 for corner in corners if not corner.stable)
    iae_values = [c.IAE_load for c in corners if c.IAE_load is not None]
    ms_values = [c.Ms for c in corners if c.Ms is not None]
    complete = not unstable and len(iae_values) == len(corners)
    return {
        "model_error_unstable_corners": float(unstable),
        "model_error_IAE_load_max": max(iae_values) if complete else None,
        "model_error_Ms_max": max(ms_values) if ms_values and not unstable else None,
    }


# --------------------------------------------------------------------------------------------
# Suggestions
# --------------------------------------------------------------------------------------------

#: The metrics ``tdid tune --json`` promises for every rule (../shared/cli-contract.md); each is
#: present for every suggestion, null where it does not exist (an unstable loop, no integral
#: action for the error integrals, no process model for an ultimate point).
CONTRACT_METRICS: tuple[str, ...] = (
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
)
#: Robustness to model error (:func:`robustness_summary`), over the four corners of ±20 % in
#: the plant's gain and dead time with the controller tuned for the nominal model:
#: ``model_error_IAE_load_max`` the worst load IAE (null if a corner is unstable),
#: ``model_error_Ms_max`` the worst Ms (null if a corner is unstable) and
#: ``model_error_unstable_corners`` how many of the four corners are unstable.
MODEL_ERROR_METRICS: tuple[str, ...] = (
    "model_error_unstable_corners",
    "model_error_IAE_load_max",
    "model_error_Ms_max",
)
NO_MODEL_WARNING = (
    "no process model (only Ku, Pu): a single point of the frequency response fixes neither the "
    "gain nor the dead time, so the loop cannot be simulated and the metrics are null; identify "
    "a FOPDT/SOPDT model to judge this suggestion"
)

#: The Ms bound of the contract's ``IAE_load_ratio_to_optimum`` and the second, aggressive one.
REFERENCE_MS = 1.4
SECOND_MS = 2.0


def _optimum_iae(
    model: DelayedModel, controller: str, ms_max: float, n: float, notes: dict[str, str]
) -> float | None:
    """IAE of the cached optimum, or None (with the reason kept in ``notes``)."""
    try:
        return optimal_controller(model, controller, ms_max, n).IAE_load
    except TuningError as error:
        notes[f"{controller}-{ms_max}"] = f"no optimum {controller} with Ms ≤ {ms_max:g}: {error}"
        return None


def evaluate_suggestions(
    model: TuningInput,
    suggestions: Sequence[Suggestion],
    *,
    model_error: bool = True,
    optimum_N: float | None = None,
    second_optimum: bool = True,
) -> None:
    """Fill ``metrics`` (and add ``warnings``) on each suggestion, in place.

    Each suggestion's ideal-form ``settings`` is judged around ``model`` with its exact dead
    time: :func:`evaluate_settings` (time-domain figures, Ms, GM, PM, DM), the load IAE as a ratio
    to the best controller of the same type (PI or PID) with Ms ≤ 1.4
    (``IAE_load_ratio_to_optimum``) and Ms ≤ 2.0 (``IAE_load_ratio_to_optimum_Ms2``), and, with
    ``model_error``, the worst load IAE and Ms over the four corners of ±20 % error in the
    plant's gain and dead time (:func:`model_error_sensitivity`). A ratio below 1 means the rule
    beats that optimum by being less robust than the bound. An unstable loop gets None metrics
    and the warning "closed loop unstable".

    Args:
        model: the model the suggestions are for; an ultimate point (Ku, Pu) has no model to
            simulate, so its suggestions only get a warning.
        suggestions: :class:`engine.tuning.base.Suggestion` objects.
        model_error: also compute the ±20 % model-error corners.
        optimum_N: derivative filter of the optimal PID (default 10, the PIDSettings default).
        second_optimum: also search the optimum with Ms ≤ 2.0 for
            ``IAE_load_ratio_to_optimum_Ms2`` (each search is about a fifth of the time); without
            it that key is left out, for an output that does not show it (``tdid tune``'s table).
    """
    if isinstance(model, UltimatePoint):
        # A point (Ku, Pu) fixes one point of G(jω) and nothing else (not the gain, not the
        # dead time), so there is no loop to simulate: every figure is null, with the reason.
        for suggestion in suggestions:
            suggestion.metrics.update(dict.fromkeys(CONTRACT_METRICS))
            suggestion.warnings.append(NO_MODEL_WARNING)
        return
    n = optimum_N if optimum_N is not None else DEFAULT_FILTER_N
    optimum_notes: dict[str, str] = {}
    judged: list[tuple[Suggestion, dict[str, float | None], list[str]]] = []
    for suggestion in suggestions:
        settings = suggestion.settings
        metrics, notes = evaluate_settings(model, settings)
        metrics["IAE_load_optimum"] = None
        metrics["IAE_load_ratio_to_optimum"] = None
        if second_optimum:
            metrics["IAE_load_ratio_to_optimum_Ms2"] = None
        kind = settings.controller_type
        iae = metrics.get("IAE_load")
        if kind in ("PI", "PID") and UNSTABLE_WARNING not in notes:
            reference = _optimum_iae(model, kind, REFERENCE_MS, n, optimum_notes)
            metrics["IAE_load_optimum"] = reference
            if iae is not None and reference:
                metrics["IAE_load_ratio_to_optimum"] = iae / reference
            if second_optimum:
                second = _optimum_iae(model, kind, SECOND_MS, n, optimum_notes)
                if iae is not None and second:
                    metrics["IAE_load_ratio_to_optimum_Ms2"] = iae / second
            notes.extend(note for key, note in optimum_notes.items() if key.startswith(f"{kind}-"))
        if model_error:
            metrics.update(dict.fromkeys(MODEL_ERROR_METRICS))
        judged.append((suggestion, metrics, notes))
    if model_error:
        # the corners of every nominally stable loop in one batch (model_error_sensitivities)
        stable = [entry for entry in judged if UNSTABLE_WARNING not in entry[2]]
        all_corners = model_error_sensitivities(model, [entry[0].settings for entry in stable])
        for (_, metrics, notes), corners in zip(stable, all_corners, strict=True):
            summary = robustness_summary(corners)
            unstable = int(summary["model_error_unstable_corners"] or 0)
            if unstable:
                notes.append(
                    f"unstable at {unstable} of {len(corners)} corners of ±20 % error in the "
                    "plant's gain and dead time"
                )
            metrics.update(summary)
    for suggestion, metrics, notes in judged:
        suggestion.metrics.update(metrics)
        suggestion.warnings.extend(notes)


def suggest_with_metrics(
    model: TuningInput, *, model_error: bool = True, **options: Any
) -> list[Suggestion]:
    """:func:`engine.tuning.suggest` with every suggestion judged by :func:`evaluate_suggestions`.

    Args:
        model: FOPDT, SOPDT, SOPDTZeta, IPDT or an ultimate point.
        model_error: also compute the ±20 % model-error corners (about three quarters of the
            time; a console can show the rest first and add them later).
        **options: passed to :func:`engine.tuning.suggest` (objective, controller, structure,
            N, b, c).

    Returns:
        The suggestions with metrics, re-ranked so that, within the same fit to the objective,
        the measured figure it cares about decides (:func:`engine.tuning.rank_suggestions`).
    """
    suggestions = suggest(model, **options)
    evaluate_suggestions(model, suggestions, model_error=model_error, optimum_N=options.get("N"))
    return rank_suggestions(suggestions, options.get("objective"))


def tuning_report_with_metrics(
    model: TuningInput, *, model_error: bool = True, second_optimum: bool = True, **options: Any
) -> TuningReport:
    """:func:`engine.tuning.tuning_report` with its suggestions judged and re-ranked.

    The CLI's ``tdid tune`` calls this, so its JSON ``metrics`` carry the contract's figures;
    ``model_error`` and ``second_optimum`` as in :func:`evaluate_suggestions`.
    """
    report = tuning_report(model, **options)
    evaluate_suggestions(
        model,
        report.suggestions,
        model_error=model_error,
        optimum_N=options.get("N"),
        second_optimum=second_optimum,
    )
    report.suggestions = rank_suggestions(report.suggestions, report.objective)
    return report
