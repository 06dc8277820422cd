"""Recording a gain schedule's runs, and the local tuning of each point (engine/gain_schedule.py).

References: the stored step window must be the method's input sample for sample, so a second
identification of the stored data (what the session browser does) must give the same model
exactly (same floats, no tolerance). On a noise-free linear FOPDT plant the approach record, a
step from the operating input to the level at t = 0, must give the plant's own K, τ, d (the
two-point method is exact up to the interpolation of level crossings between samples: 1 %, as
in test_gain_schedule.py). The local tuning is SIMC PI (Skogestad 2003, eqs. (16)–(17) with
τc = d): Kc = τ/(K(τc + d)), Ti = min(τ, 4(τc + d)), computed here by hand from the entry.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from drivers.registry import plant_from_spec
from engine.data import ExperimentData
from engine.errors import TdidValueError, TuningError
from engine.experiments import experiment_from_spec
from engine.gain_schedule import (
    LevelWindow,
    identify_gain_schedule,
    local_tuning,
)
from engine.identification.base import identify
from engine.plant import ListSink, SimulatedClock

PLANT = "fopdt:K=2,tau=1.5,d=0.8,umin=0,umax=10,u0=5"


def _samples(sink: ListSink) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    data = np.array(sink.samples, dtype=float)
    return data[:, 0], data[:, 1], data[:, 2], data[:, 3]


class _Columns:
    def __init__(self, sink: ListSink) -> None:
        self.t, self.r, self.u, self.y = _samples(sink)


def test_window_indices_follow_the_runner_sample_times() -> None:
    # settle 10 s, record 20 s at h = 0.3 s: baseline = min(2.5, 4) = 2.5 s, so the window
    # starts at the first k·0.3 ≥ 7.5 (k = 25) and the step at the first k·0.3 ≥ 10 (k = 34).
    window = LevelWindow.of(10.0, 20.0, 0.3)
    assert (window.first, window.step) == (25, 34)
    assert window.step_start == pytest.approx(34 * 0.3 - 25 * 0.3, abs=1e-12)
    # Exact multiples are not pushed one sample late by rounding: 0.1·60 = 6.000000000000001.
    assert LevelWindow.of(8.0, 10.0, 0.1).first == 60


def test_each_point_is_recorded_as_approach_and_window_and_reidentifies_the_same() -> None:
    plant = plant_from_spec(PLANT)
    sinks: dict[tuple[float, float], tuple[ListSink, ListSink]] = {}

    def sink_for_point(level: float, step: float) -> tuple[ListSink, ListSink]:
        sinks[(level, step)] = (ListSink(), ListSink())
        return sinks[(level, step)]

    schedule = identify_gain_schedule(
        plant,
        [2.0, 8.0],
        step=1.0,
        settle=15.0,
        record=15.0,
        sample_period=0.02,
        sink_for_point=sink_for_point,
    )
    assert sorted(sinks) == [(2.0, 1.0), (8.0, 1.0)]
    window = LevelWindow.of(15.0, 15.0, 0.02)
    total = round(30.0 / 0.02) + 1
    for entry in schedule.entries:
        approach, step_window = sinks[(entry.input_level, entry.step)]
        assert approach.status == step_window.status == "completed"
        # Every sample of the run is in exactly one of the two records.
        assert len(approach.samples) == window.first
        assert len(approach.samples) + len(step_window.samples) == total
        assert step_window.meta["experiment"] == window.step_spec(1.0)
        assert step_window.meta["initial_input"] == entry.input_level
        assert step_window.meta["schedule"]["part"] == "step"
        assert approach.meta["schedule"]["part"] == "approach"
        assert (
            approach.meta["experiment"] == f"step:amplitude={entry.input_level - 5.0!r},start=0.0"
        )
        stored = _Columns(step_window)
        assert stored.t[0] == 0.0
        # The session browser's re-identification: the stored spec, samples and initial input.
        again = identify(
            "two-point",
            ExperimentData.from_recorded(
                stored,
                experiment_from_spec(step_window.meta["experiment"]),
                step_window.meta["initial_input"],
            ),
        )
        assert again.model.as_dict() == entry.model
        assert again.as_dict()["fit"] == entry.result["fit"]
        # The approach is a true step from the operating input (u0 = 5) to the level.
        moved = _Columns(approach)
        first = identify(
            "two-point",
            ExperimentData.from_recorded(
                moved,
                experiment_from_spec(approach.meta["experiment"]),
                approach.meta["initial_input"],
            ),
        )
        params = first.model.as_dict()
        assert params["K"] == pytest.approx(2.0, rel=0.01)
        assert params["tau"] == pytest.approx(1.5, rel=0.01)
        assert params["d"] == pytest.approx(0.8, rel=0.01)
        # The entry carries the whole identification result for the session.
        assert entry.result["method"] == "two-point" and entry.result["model"] == entry.model


class _CancelAfter(SimulatedClock):
    """Sets ``cancel`` at its ``at``-th wait: an abort at a known sample, without timing."""

    def __init__(self, at: int, cancel: threading.Event) -> None:
        super().__init__()
        self.at, self.calls, self.cancel = at, 0, cancel

    def sleep_until(self, deadline: float, cancel: threading.Event) -> None:
        self.calls += 1
        if self.calls == self.at:
            self.cancel.set()
        super().sleep_until(deadline, cancel)


def test_an_abort_in_the_approach_ends_that_record_and_creates_no_window() -> None:
    plant = plant_from_spec(PLANT)
    cancel = threading.Event()
    approach, step_window = ListSink(), ListSink()
    with pytest.raises(TdidValueError, match="stopped early"):
        identify_gain_schedule(
            plant,
            [2.0],
            step=1.0,
            settle=10.0,
            record=10.0,
            sample_period=0.1,
            clock=_CancelAfter(20, cancel),
            cancel=cancel,
            sink_for_point=lambda level, step: (approach, step_window),
        )
    assert approach.status == "aborted" and approach.reason == "aborted by the operator"
    assert len(approach.samples) == 19
    assert step_window.status is None and not step_window.samples and not step_window.meta


def test_an_abort_in_the_window_ends_the_window_record() -> None:
    plant = plant_from_spec(PLANT)
    cancel = threading.Event()
    approach, step_window = ListSink(), ListSink()
    with pytest.raises(TdidValueError, match="stopped early"):
        identify_gain_schedule(
            plant,
            [2.0],
            step=1.0,
            settle=10.0,
            record=10.0,
            sample_period=0.1,
            clock=_CancelAfter(150, cancel),
            cancel=cancel,
            sink_for_point=lambda level, step: (approach, step_window),
        )
    window = LevelWindow.of(10.0, 10.0, 0.1)
    assert approach.status == "completed" and len(approach.samples) == window.first
    assert step_window.status == "aborted"
    assert len(approach.samples) + len(step_window.samples) == 149


def test_local_tuning_is_simc_pi_of_each_point() -> None:
    plant = plant_from_spec("ph:noise=0")
    schedule = identify_gain_schedule(plant, [20.0, 50.0], step=5.0, settle=30.0, record=30.0)
    for entry in schedule.entries:
        tuning = local_tuning(entry)
        tau_c = entry.d
        assert tuning["rule"] == "simc-pi" and tuning["controller"] == "PI"
        assert tuning["Kc"] == pytest.approx(entry.tau / (entry.K * (tau_c + entry.d)), rel=1e-12)
        assert tuning["Ti"] == pytest.approx(min(entry.tau, 4.0 * (tau_c + entry.d)), rel=1e-12)
        assert tuning["Td"] == 0.0
    # Kc·K = τ/(2d) at every level: the loop gain the schedule keeps while K changes ×25.
    low, mid = schedule.entries
    assert mid.K > 20.0 * low.K
    for entry in (low, mid):
        assert local_tuning(entry)["Kc"] * entry.K == pytest.approx(entry.tau / (2.0 * entry.d))


def test_local_tuning_refuses_unknown_and_non_fopdt_rules() -> None:
    plant = plant_from_spec(PLANT)
    entry = identify_gain_schedule(plant, [5.0], step=1.0, settle=10.0, record=10.0).entries[0]
    with pytest.raises(TuningError, match="unknown tuning rule"):
        local_tuning(entry, "no-such-rule")
    with pytest.raises(TuningError, match="a schedule has FOPDT ones"):
        local_tuning(entry, "simc-sopdt-pid")
