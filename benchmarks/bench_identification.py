"""Accuracy and speed of every registered identification method (issue 3, "Benchmarks").

Accuracy: each method runs on its proper experiment (the first kind in its registry entry that a
default spec exists for, ``prbs`` standing in for ``data``; methods that also take a ``step`` run
on both), on several plants, at measurement noise of 0, 1 % and 3 % of the response to a unit
input change (σ = level·|K|), for many noise seeds. Reported per (method, plant, experiment,
noise): runs that failed with a clear error, the bias and spread (standard deviation) of K, τ and
d in percent of the reference value, and the median fit of the model's step response to the true
plant's noise-free step response (nrmse %, so noise does not lower it by itself).

Reference values: the plant's own parameters when the method's structure is the plant's; else
(FOPDT of a SOPDT or of 1/(1+s)^4) the best output-error model of that structure on the plant's
noise-free step response, which is the model any method would ideally give (marked ``~``). For
the PT326 preset the reference is its nominal small-signal model (Kealy 2003, eq. 3.29), so its
bias includes the preset's static input curve.

"Noise damage" ranks the methods by the error the noise adds to their own noise-free result
(change of bias plus spread of τ and d), with the share of runs that failed.

Experiments (per plant, T = sum of time constants + delay, (Ku, ωu) from the exact phase
crossover): unit step / pulse of width T/2 / PRBS with a T/4 clock over 30 T; a sweep at 0.1, 0.3,
0.6 and 1 ωu; P control at Ku/2 and PI at Kc = Ku/2, Ti = Pu/2 with a setpoint step of half the
gain; relays ±0.5 about u0 (biased +0.7/−0.3 for the biased and SOPDT relay methods, hysteresis
0.08·K for the hysteresis method). Methods are run on plants of their own structure or a more
complex one (a SOPDT method is not judged on a first-order plant).

For PEM the spread is compared with the Cramér–Rao bound σ(JᵀJ)⁻¹ᐟ² at the true parameters
(``CRB ×`` = observed spread / bound; 1.0 is efficient).

Speed: each method on its experiment recorded at 10 000 samples, median of repeats; targets
< 50 ms per method and < 1 s for PEM.
"""

from __future__ import annotations

import os

# OpenBLAS threads spin-wait: on a loaded machine the tiny matrices of each simulation (expm,
# eigenvalues of 2×2 to 5×5) then run 10–50× slower than single-threaded. This only takes effect
# when numpy is not imported yet (run this module directly, or set it for the whole process).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import math
import statistics
import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import optimize

from drivers.registry import plant_from_spec
from drivers.simulated import SimulatedPlant
from engine.data import ExperimentData
from engine.errors import TdidValueError
from engine.experiments import ExperimentContext, experiment_from_spec
from engine.identification import load_all
from engine.identification.base import IdentificationResult, MethodInfo, identify
from engine.identification.pem import cramer_rao_std
from engine.identification.validation import fit_metrics
from engine.models import (
    FOPDT,
    IPDT,
    DelayedModel,
    DelayedTransferFunction,
    frequency_response,
    sopdt,
)
from engine.runner import run_experiment
from engine.simulation import simulate

FloatArray = NDArray[np.float64]

NOISE_LEVELS = (0.0, 0.01, 0.03)


@dataclass(frozen=True)
class PlantCase:
    """A benchmark plant.

    Attributes:
        name: short label.
        spec: plant spec without noise/seed (they are appended).
        model: its linear model around the operating point.
        operating_input: u0 of the spec.
        sample_period: h for its experiments, s.
    """

    name: str
    spec: str
    model: DelayedModel
    operating_input: float
    sample_period: float

    @property
    def gain(self) -> float:
        num, den = self.model.rational()
        if den[-1] == 0.0:
            return float(num[-1] / den[-2])
        return float(num[-1] / den[-1])

    @property
    def integrating(self) -> bool:
        return bool(self.model.rational()[1][-1] == 0.0)

    @property
    def time_scale(self) -> float:
        """Sum of time constants plus delay (mean residence time), s."""
        if self.integrating:
            return 2.0 * self.model.dead_time + 1.0
        num, den = self.model.rational()
        return float(
            den[-2] / den[-1] - num[-2] / num[-1] if num.size > 1 else den[-2] / den[-1]
        ) + (self.model.dead_time)

    def with_noise(self, sigma: float, seed: int) -> str:
        return f"{self.spec}{':' if ':' not in self.spec else ','}noise={sigma!r},seed={seed}"


PLANTS: tuple[PlantCase, ...] = (
    PlantCase("thesis", "fopdt:K=1,tau=1,d=1", FOPDT(K=1.0, tau=1.0, d=1.0), 0.0, 0.05),
    PlantCase("pt326", "pt326", FOPDT(K=1.1, tau=0.6, d=0.26), 2.5, 0.02),
    PlantCase(
        "sopdt", "sopdt:K=1,tau1=2,tau2=0.5,d=1", sopdt(K=1.0, tau1=2.0, tau2=0.5, d=1.0), 0.0, 0.1
    ),
    PlantCase(
        "lag4",
        "tf:num=1,den=1 4 6 4 1,d=0",
        DelayedTransferFunction(num=(1.0,), den=(1.0, 4.0, 6.0, 4.0, 1.0), d=0.0),
        0.0,
        0.1,
    ),
    PlantCase("ipdt", "ipdt:K=0.5,d=1", IPDT(K=0.5, d=1.0), 0.0, 0.05),
)


def ultimate_point(model: DelayedModel) -> tuple[float, float]:
    """(Ku, ωu) from the exact phase crossover arg G(jω) = −π."""

    def phase(w: float) -> float:
        return float(np.unwrap(np.angle(frequency_response(model, np.geomspace(1e-3, w, 400))))[-1])

    grid = np.geomspace(1e-2, 1e2, 200)
    phases = np.unwrap(np.angle(frequency_response(model, grid)))
    index = int(np.nonzero(phases < -math.pi)[0][0])
    wu = float(optimize.brentq(lambda w: phase(w) + math.pi, grid[index - 1], grid[index]))
    ku = 1.0 / float(abs(frequency_response(model, np.array([wu]))[0]))
    return ku, wu


def _round_to(value: float, h: float) -> float:
    return max(h, round(value / h) * h)


def experiment_spec(kind: str, plant: PlantCase, variant: str = "") -> tuple[str, float] | None:
    """A sensible default spec of ``kind`` for ``plant`` and its duration, or None."""
    h, T, u0, K = plant.sample_period, plant.time_scale, plant.operating_input, abs(plant.gain)
    ku, wu = ultimate_point(plant.model)
    pu = 2.0 * math.pi / wu
    start = _round_to(0.5 * T, h)
    if kind == "step":
        return f"step:amplitude=1,start={start:g}", start + 12.0 * T
    if kind == "pulse":
        width = _round_to(0.5 * T, h)
        return f"pulse:amplitude=1,width={width:g},start={start:g}", start + 15.0 * T
    if kind == "sine":
        return f"sine:amplitude=1,omega={0.5 * wu:.4g}", 20.0 * 2.0 * math.pi / (0.5 * wu)
    if kind == "sweep":
        omegas = " ".join(f"{f * wu:.4g}" for f in (0.1, 0.3, 0.6, 1.0))
        spec = experiment_from_spec(f"sweep:amplitude=1,omegas={omegas},cycles=5,settle=2")
        return spec.spec_text, float(spec.natural_duration() or 0.0)
    if kind == "p-step":
        return f"p-step:Kc={0.5 * ku:.4g},step={0.5 * K:.4g},start={start:g}", start + 25.0 * T
    if kind == "pi-step":
        return (
            # Kc = Ku/2, Ti = Pu/2: about 30 % overshoot, the underdamped response the PI
            # methods need (a milder setting gave no second peak on the thesis plant)
            f"pi-step:Kc={0.5 * ku:.4g},Ti={0.5 * pu:.4g},step={0.5 * K:.4g},start={start:g}",
            start + 30.0 * T,
        )
    if kind == "relay":
        if variant == "biased":
            return f"relay:high={u0 + 0.7:g},low={u0 - 0.3:g}", 12.0 * pu + 4.0 * T
        if variant == "hysteresis":
            return (
                f"relay:high={u0 + 0.5:g},low={u0 - 0.5:g},hysteresis={0.08 * K:.4g}",
                14.0 * pu + 4.0 * T,
            )
        return f"relay:high={u0 + 0.5:g},low={u0 - 0.5:g}", 12.0 * pu + 4.0 * T
    if kind in ("prbs", "data"):
        period = _round_to(0.25 * T, h)
        return f"prbs:amplitude=1,period={period:g},start={start:g},seed=1", start + 30.0 * T
    return None


#: Methods that need a particular variant of their experiment (biased relay, hysteresis).
RELAY_VARIANTS = {
    "relay-biased": "biased",
    "relay-simple-sopdt": "biased",
    "relay-yu-sopdt": "biased",
    "relay-hysteresis": "hysteresis",
}


def method_kinds(info: MethodInfo) -> list[str]:
    """The experiment kinds a method is benchmarked on."""
    kinds = ["prbs" if k == "data" and "prbs" in info.experiments else k for k in info.experiments]
    usable = [k for k in kinds if experiment_spec(k, PLANTS[0]) is not None]
    if not usable:
        return []
    chosen = [usable[0]]
    if "step" in usable and "step" not in chosen:
        chosen.append("step")
    return chosen


#: Plants each model structure is benchmarked on: its own and more complex ones (a SOPDT of a
#: first-order plant is over-parameterised and has no reference to be judged against).
STRUCTURE_PLANTS = {
    "fopdt": ("thesis", "pt326", "sopdt", "lag4"),
    "sopdt": ("sopdt", "lag4"),
    "sopdt-zeta": ("sopdt", "lag4"),
    "ipdt": ("ipdt",),
}


def suits(info: MethodInfo, plant: PlantCase) -> bool:
    return plant.name in STRUCTURE_PLANTS.get(info.model, ("thesis", "pt326", "sopdt", "lag4"))


class DataFactory:
    """Recorded experiments, cached: open-loop noise is added to one noise-free run per spec."""

    def __init__(self) -> None:
        self._clean: dict[tuple[str, str, float], ExperimentData] = {}
        self._cache: dict[tuple[str, str, float, float, int], ExperimentData] = {}

    def clean(self, plant: PlantCase, spec: str, duration: float) -> ExperimentData:
        key = (plant.name, spec, duration)
        if key not in self._clean:
            self._clean[key] = self._run(plant.with_noise(0.0, 0), spec, duration, plant)
        return self._clean[key]

    def get(
        self, plant: PlantCase, spec: str, duration: float, level: float, seed: int
    ) -> ExperimentData:
        key = (plant.name, spec, duration, level, seed)
        if key in self._cache:
            return self._cache[key]
        sigma = level * abs(plant.gain)
        experiment = experiment_from_spec(spec)
        if experiment.loop == "closed" and level > 0.0:
            data = self._run(plant.with_noise(sigma, seed), spec, duration, plant)
        else:
            clean = self.clean(plant, spec, duration)
            y = clean.y
            if level > 0.0:
                y = y + np.random.default_rng(seed).normal(0.0, sigma, y.size)
                y = _sensor(plant, y)
            data = ExperimentData(
                clean.t, clean.r, clean.u, y, clean.experiment, clean.initial_input
            )
        if len(self._cache) > 4000:
            self._cache.clear()
        self._cache[key] = data
        return data

    @staticmethod
    def _run(plant_spec: str, spec: str, duration: float, plant: PlantCase) -> ExperimentData:
        device = plant_from_spec(plant_spec)
        device.open(plant.sample_period)
        experiment = experiment_from_spec(spec)
        run = run_experiment(
            device, experiment, duration=duration, sample_period=plant.sample_period
        )
        device.close()
        return ExperimentData.from_recorded(run, experiment, run.initial_input)


def _sensor(plant: PlantCase, y: FloatArray) -> FloatArray:
    """The preset's sensor range and quantisation, applied after the noise as the plant does."""
    device = plant_from_spec(plant.spec)
    if not isinstance(device, SimulatedPlant):
        return y
    options = device.options
    if options.output_min is not None or options.output_max is not None:
        y = np.clip(y, options.output_min, options.output_max)
    if options.quantization > 0.0:
        y = np.round(y / options.quantization) * options.quantization
    return np.asarray(y, dtype=float)


def reference_model(plant: PlantCase, structure: str, cache: dict[Any, Any]) -> tuple[Any, bool]:
    """(reference parameters dict, exact?) for a method structure on a plant."""
    key = (plant.name, structure)
    if key in cache:
        cached: tuple[Any, bool] = cache[key]
        return cached
    value: tuple[dict[str, Any] | None, bool]
    if plant.model.structure == structure:
        value = (plant.model.as_dict(), True)
    else:
        pem_id = f"pem-{structure}"
        spec, duration = experiment_spec("step", plant) or ("", 0.0)
        data = DataFactory().clean(plant, spec, duration)
        try:
            value = (identify(pem_id, data).model.as_dict(), False)
        except (TdidValueError, KeyError):
            value = (None, False)
    cache[key] = value
    return value


def true_step_fit(model: DelayedModel, plant: PlantCase) -> float:
    """nrmse % of the model's unit-step response against the true plant's, over 12 T."""
    h = plant.sample_period
    n = int(12.0 * plant.time_scale / h) + 1
    u = np.ones(n)
    truth = simulate(plant.model, u, h)
    return fit_metrics(truth, simulate(model, u, h), 0).nrmse_percent


def time_constant(params: dict[str, Any]) -> float:
    return float(params.get("tau", params.get("tau1", math.nan)))


@dataclass
class Cell:
    """Accumulated results of one (method, plant, kind, noise) combination."""

    K: list[float]
    tau: list[float]
    d: list[float]
    fit: list[float]
    failures: int = 0
    crashes: int = 0
    first_error: str = ""


def evaluate(
    methods: dict[str, MethodInfo],
    plants: Iterable[PlantCase],
    seeds: int,
    factory: DataFactory,
    progress: Callable[[str], None],
) -> tuple[list[dict[str, Any]], dict[Any, Any]]:
    rows: list[dict[str, Any]] = []
    references: dict[Any, Any] = {}
    crb_rows: dict[Any, Any] = {}
    for plant in plants:
        for method_id, info in methods.items():
            if not suits(info, plant):
                continue
            reference, exact = reference_model(plant, info.model, references)
            for kind in method_kinds(info):
                variant = RELAY_VARIANTS.get(method_id, "") if kind == "relay" else ""
                made = experiment_spec(kind, plant, variant)
                if made is None:
                    continue
                spec, duration = made
                for level in NOISE_LEVELS:
                    cell = Cell([], [], [], [])
                    for seed in range(1 if level == 0.0 else seeds):
                        data = factory.get(plant, spec, duration, level, seed)
                        try:
                            result = identify(method_id, data)
                        except TdidValueError as error:
                            cell.failures += 1
                            cell.first_error = cell.first_error or str(error)
                            continue
                        except Exception as error:  # a bug in a method: count it, keep going
                            cell.crashes += 1
                            cell.first_error = (
                                cell.first_error or f"{type(error).__name__}: {error}"
                            )
                            continue
                        _accumulate(cell, result, plant)
                    rows.append(_summary(method_id, plant, kind, level, cell, reference, exact))
                    if method_id.startswith("pem-") and level > 0.0 and exact:
                        crb_rows[(method_id, plant.name, kind, level)] = _crb(
                            plant, factory.clean(plant, spec, duration), level, cell, method_id
                        )
            progress(f"{plant.name}: {method_id}")
    return rows, crb_rows


def _accumulate(cell: Cell, result: IdentificationResult, plant: PlantCase) -> None:
    params = result.model.as_dict()
    cell.K.append(float(params["K"]))
    cell.tau.append(time_constant(params))
    cell.d.append(float(params["d"]))
    cell.fit.append(true_step_fit(result.model, plant))


def _stats(values: list[float], reference: float | None) -> tuple[float, float]:
    if not values or reference is None or not math.isfinite(reference) or reference == 0.0:
        return math.nan, math.nan
    array = np.asarray(values)
    bias = 100.0 * (float(np.mean(array)) - reference) / abs(reference)
    spread = 100.0 * float(np.std(array, ddof=1)) / abs(reference) if array.size > 1 else 0.0
    return bias, spread


def _summary(
    method_id: str,
    plant: PlantCase,
    kind: str,
    level: float,
    cell: Cell,
    reference: dict[str, Any] | None,
    exact: bool,
) -> dict[str, Any]:
    ref = reference or {}
    runs = len(cell.K) + cell.failures + cell.crashes
    row: dict[str, Any] = {
        "method": method_id,
        "plant": plant.name,
        "kind": kind,
        "noise": level,
        "runs": runs,
        "failed": cell.failures,
        "crashed": cell.crashes,
        "exact_reference": exact,
        "fit": float(np.median(cell.fit)) if cell.fit else math.nan,
        "error": cell.first_error,
    }
    ref_tau = time_constant(ref) if ref else None
    for name, values, value in (
        ("K", cell.K, ref.get("K")),
        ("tau", cell.tau, ref_tau),
        ("d", cell.d, ref.get("d")),
    ):
        # a zero reference (a delay of 0) has no relative error: shown as —
        bias, spread = _stats(values, value)
        row[f"{name}_bias"], row[f"{name}_spread"] = bias, spread
    return row


def _crb(
    plant: PlantCase, clean: ExperimentData, level: float, cell: Cell, method_id: str
) -> dict[str, float]:
    sigma = level * abs(plant.gain)
    # the same choice as pem-*'s default input_offset
    estimate_input = clean.experiment.kind == "data" or plant.integrating
    bound = cramer_rao_std(plant.model, clean, sigma, estimate_input=estimate_input)
    observed = {"K": cell.K, "tau": cell.tau, "d": cell.d}
    key_map = {"K": "K", "tau": "tau" if "tau" in bound else "tau1", "d": "d"}
    ratios: dict[str, float] = {}
    true = plant.model.as_dict()
    for name, values in observed.items():
        key = key_map[name]
        if key not in bound or key not in true:
            ratios[name] = ratios[f"{name}_bound_percent"] = math.nan
            continue
        b = bound[key]
        ratios[name] = float(np.std(values, ddof=1)) / b if len(values) > 1 and b > 0 else math.nan
        ratios[f"{name}_bound_percent"] = 100.0 * b / abs(float(true[key]))
    return ratios


def _fmt(value: float, width: int = 7, digits: int = 1) -> str:
    if value is None or not math.isfinite(value):
        return f"{'—':>{width}}"
    return f"{value:>{width}.{digits}f}"


def print_accuracy(rows: list[dict[str, Any]], seeds: int) -> None:
    print(
        f"Accuracy: bias and spread (std) in % of the reference, {seeds} seeds per noise level "
        "(1 run at noise 0); fit = median nrmse % of the model's step response vs the true plant; "
        "fail = clear errors (IdentificationError & co), crash = other exceptions; "
        "~ = reference is the best model of that structure, not the plant itself"
    )
    header = (
        f"{'method':<20}{'plant':<8}{'exp':<8}{'noise':>6}{'fail':>6}"
        f"{'K bias':>8}{'K sd':>7}{'τ bias':>8}{'τ sd':>7}{'d bias':>8}{'d sd':>7}{'fit%':>7}"
    )
    print(header)
    print("-" * len(header))
    for row in rows:
        fail = f"{row['failed'] + row['crashed']}/{row['runs']}"
        marker = "" if row["exact_reference"] else "~"
        print(
            f"{row['method']:<20}{(marker + row['plant']):<8}{row['kind']:<8}"
            f"{100 * row['noise']:>5.0f}%{fail:>6}"
            f"{_fmt(row['K_bias'], 8)}{_fmt(row['K_spread'])}"
            f"{_fmt(row['tau_bias'], 8)}{_fmt(row['tau_spread'])}"
            f"{_fmt(row['d_bias'], 8)}{_fmt(row['d_spread'])}{_fmt(row['fit'])}"
        )
    errors = {(r["method"], r["error"]) for r in rows if r["error"] and r["crashed"]}
    for method_id, message in sorted(errors):
        print(f"  crash in {method_id}: {message[:120]}")
    for row in rows:
        if row["runs"] and row["failed"] == row["runs"]:
            print(
                f"  {row['method']} on {row['plant']} ({row['kind']}, noise "
                f"{100 * row['noise']:.0f} %) always failed: {row['error'][:110]}"
            )


def print_noise_summary(rows: list[dict[str, Any]]) -> None:
    """Which methods the noise hurts: error added by noise, against the same method without it.

    Per plant: |τ bias − τ bias at 0 %| + τ sd + |d bias − d bias at 0 %| + d sd (percent), so a
    method's structural bias on a plant it does not fit exactly is not counted as noise damage.
    """
    print(
        "\nNoise damage: mean over plants of |τ bias − its value at 0 %| + τ sd + the same for d, %"
    )
    clean: dict[tuple[str, str, str], dict[str, Any]] = {
        (r["method"], r["plant"], r["kind"]): r for r in rows if r["noise"] == 0.0
    }
    table: dict[str, dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    failures: dict[str, dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        name = f"{row['method']} ({row['kind']})"
        if row["runs"]:
            failures[name][row["noise"]].append((row["failed"] + row["crashed"]) / row["runs"])
        base = clean.get((row["method"], row["plant"], row["kind"]))
        if base is None:
            continue
        parts = [
            abs(row["tau_bias"] - base["tau_bias"]),
            row["tau_spread"],
            abs(row["d_bias"] - base["d_bias"]),
            row["d_spread"],
        ]
        if not math.isfinite(parts[0]):  # no τ (IPDT): the delay alone
            parts = parts[2:]
        if all(math.isfinite(p) for p in parts):
            table[name][row["noise"]].append(sum(parts))
    levels = NOISE_LEVELS[1:]
    print(
        f"{'method (experiment)':<34}"
        + "".join(f"{100 * n:>8.0f}%" for n in levels)
        + "".join(f"{'fail ' + format(100 * n, '.0f') + '%':>10}" for n in levels)
    )
    ordered = sorted(
        table.items(), key=lambda item: statistics.mean(item[1].get(levels[-1], [math.inf]))
    )
    for name, by_level in ordered:
        cells = "".join(
            _fmt(statistics.mean(by_level[n]), 9) if by_level.get(n) else f"{'—':>9}"
            for n in levels
        )
        failed = "".join(
            _fmt(100.0 * statistics.mean(failures[name][n]), 9) + "%"
            if failures[name].get(n)
            else f"{'—':>10}"
            for n in levels
        )
        print(f"{name:<34}{cells}{failed}")


def print_crb(crb_rows: dict[Any, Any]) -> None:
    if not crb_rows:
        return
    print(
        "\nPEM against the Cramér–Rao bound: observed spread / bound (1.0 = efficient); "
        "bound in % of the true value"
    )
    print(
        f"{'method':<16}{'plant':<8}{'exp':<7}{'noise':>6}"
        f"{'K ×':>7}{'τ ×':>7}{'d ×':>7}{'K crb%':>8}{'τ crb%':>8}{'d crb%':>8}"
    )
    for (method_id, plant, kind, level), r in sorted(crb_rows.items()):
        print(
            f"{method_id:<16}{plant:<8}{kind:<7}{100 * level:>5.0f}%"
            f"{_fmt(r['K'], 7, 2)}{_fmt(r['tau'], 7, 2)}{_fmt(r['d'], 7, 2)}"
            f"{_fmt(r['K_bound_percent'], 8, 2)}{_fmt(r['tau_bound_percent'], 8, 2)}"
            f"{_fmt(r['d_bound_percent'], 8, 2)}"
        )


def long_records(methods: dict[str, MethodInfo]) -> Iterator[tuple[str, str, ExperimentData]]:
    """(method, experiment kind, record): 10 000 samples of each method's own experiment, with
    1 % noise, on a plant of the method's own structure (so a fit is not degenerate)."""
    for method_id, info in methods.items():
        plant = {"ipdt": PLANTS[4], "sopdt": PLANTS[2], "sopdt-zeta": PLANTS[2]}.get(
            info.model, PLANTS[0]
        )
        kinds = method_kinds(info)
        if not kinds:
            continue
        kind = kinds[0]
        variant = RELAY_VARIANTS.get(method_id, "") if kind == "relay" else ""
        made = experiment_spec(kind, plant, variant)
        if made is None:
            continue
        spec, duration = made
        h = duration / 9999.0
        case = PlantCase(plant.name, plant.spec, plant.model, plant.operating_input, h)
        # open-loop inputs are computed directly; closed loops run through the runner
        yield method_id, kind, _fast_data(case, spec, duration, 0.01 * abs(case.gain))


def timing(methods: dict[str, MethodInfo], repeats: int) -> list[tuple[str, str, float, float]]:
    """(method, experiment, median ms, target ms) on 10 000 samples of its experiment."""
    results = []
    for method_id, kind, data in long_records(methods):
        target = 1000.0 if method_id.startswith("pem-") else 50.0
        times = []
        for _ in range(repeats if not method_id.startswith("pem-") else max(3, repeats // 2)):
            start = time.perf_counter()
            try:
                identify(method_id, data)
            except TdidValueError:
                pass
            except Exception:  # a crashing method is reported in the accuracy table
                pass
            times.append(1000.0 * (time.perf_counter() - start))
        results.append(
            (method_id, f"{kind} ({data.t.size} samples)", statistics.median(times), target)
        )
    return results


def _fast_data(plant: PlantCase, spec: str, duration: float, sigma: float) -> ExperimentData:
    experiment = experiment_from_spec(spec)
    if experiment.loop == "closed":
        return DataFactory._run(plant.with_noise(sigma, 1), spec, duration, plant)
    h = plant.sample_period
    t = np.arange(round(duration / h) + 1, dtype=float) * h
    experiment.begin(ExperimentContext(plant.operating_input, 0.0, h))
    u = np.array([experiment.input_at(float(tk), 0.0)[1] for tk in t])
    y = simulate(plant.model, u - plant.operating_input, h)
    y = y + np.random.default_rng(1).normal(0.0, sigma, y.size)
    return ExperimentData(t, np.full(t.size, math.nan), u, y, experiment, plant.operating_input)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="5 seeds, two plants, fewer repeats")
    parser.add_argument("--seeds", type=int, default=None, help="noise seeds per level (30)")
    parser.add_argument("--methods", default="", help="comma-separated method ids (default all)")
    parser.add_argument("--plants", default="", help="comma-separated plant names (default all)")
    parser.add_argument("--no-timing", action="store_true", help="skip the timing table")
    parser.add_argument("--verbose", action="store_true", help="print progress")
    args = parser.parse_args(argv)
    seeds = args.seeds or (5 if args.quick else 30)
    methods = dict(load_all())
    if args.methods:
        wanted = set(args.methods.split(","))
        methods = {k: v for k, v in methods.items() if k in wanted}
    plants: list[PlantCase] = list(PLANTS)
    if args.plants:
        names = set(args.plants.split(","))
        plants = [p for p in PLANTS if p.name in names]
    elif args.quick:
        plants = [PLANTS[0], PLANTS[2], PLANTS[4]]  # thesis, sopdt, ipdt
    factory = DataFactory()
    started = time.perf_counter()

    def progress(message: str) -> None:
        if args.verbose:
            print(f"  [{time.perf_counter() - started:6.1f} s] {message}", flush=True)

    rows, crb_rows = evaluate(methods, plants, seeds, factory, progress)
    print_accuracy(rows, seeds)
    print_noise_summary(rows)
    print_crb(crb_rows)
    if not args.no_timing:
        repeats = 3 if args.quick else 7
        print(f"\nTime per method on 10 000 samples (median of {repeats} runs; PEM fewer)")
        print(f"{'method':<22}{'experiment':<26}{'ms':>9}{'target':>9}  ok")
        for method_id, experiment, ms, target in timing(methods, repeats):
            ok = "yes" if ms < target else "NO"
            print(f"{method_id:<22}{experiment:<26}{ms:>9.1f}{target:>9.0f}  {ok}")


if __name__ == "__main__":
    main()
