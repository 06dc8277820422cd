"""Experiments and the discrete PID they use."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.registry import plant_from_spec
from engine.controller import DiscretePID, PIDSettings
from engine.errors import SpecError, TuningError
from engine.experiments import SweepExperiment, experiment_from_spec
from engine.runner import run_experiment


def run(plant_spec: str, experiment_spec: str, duration: float, h: float = 0.01):  # type: ignore[no-untyped-def]
    plant = plant_from_spec(plant_spec)
    plant.open(h)
    return run_experiment(
        plant, experiment_from_spec(experiment_spec), duration=duration, sample_period=h
    )


def test_pulse_sine_and_sweep_inputs() -> None:
    pulse = run("fopdt:u0=1", "pulse:amplitude=2,width=0.5,start=1", 3.0)
    assert np.count_nonzero(pulse.u == 3.0) == 50 and pulse.u[0] == 1.0 and pulse.u[-1] == 1.0
    sine = run("fopdt", "sine:amplitude=0.25,omega=2,offset=0.3", 2.0)
    assert np.allclose(sine.u, 0.3 + 0.25 * np.sin(2.0 * sine.t), atol=1e-12)
    sweep = experiment_from_spec("sweep:amplitude=0.25,omegas=1 2,offset=0,cycles=5,settle=2")
    assert isinstance(sweep, SweepExperiment)
    # Each frequency holds settle + cycles = 7 periods: 7·2π/1 + 7·2π/2.
    assert sweep.natural_duration() == pytest.approx(7 * 2 * math.pi + 7 * math.pi)
    assert sweep.segments[1].analysis_start == pytest.approx(7 * 2 * math.pi + 2 * math.pi)


def test_p_step_settles_at_the_closed_loop_gain() -> None:
    """P control of K e^{-ds}/(1+τs): y∞ = KcK/(1 + KcK)·step (the offset of P control)."""
    result = run("fopdt:K=1,tau=1,d=0.5", "p-step:Kc=1.5,step=1,start=1", 40.0)
    assert result.r[-1] == 1.0 and result.r[0] == 0.0
    assert result.y[-1] == pytest.approx(1.5 / 2.5, abs=1e-6)


def test_pi_step_removes_the_offset_and_setpoint_is_absolute() -> None:
    result = run("fopdt:K=2,tau=1,d=0.3,y0=5", "pi-step:Kc=0.5,Ti=1,setpoint=6,start=1", 30.0)
    assert result.y[-1] == pytest.approx(6.0, abs=1e-4)


def test_relay_switches_with_hysteresis() -> None:
    result = run("fopdt:K=1,tau=1,d=0.5", "relay:high=1,low=-1,hysteresis=0.1,setpoint=0", 20.0)
    assert set(np.unique(result.u)) == {-1.0, 1.0}
    switches = np.nonzero(np.diff(result.u))[0] + 1
    errors = result.r[switches] - result.y[switches]
    # The relay only switches once the error has passed the hysteresis band.
    assert np.all(np.abs(errors) >= 0.1)


@pytest.mark.parametrize(
    "spec, fragment",
    [
        ("step:amplitude=0", "non-zero"),
        ("pulse:width=-1", "width"),
        ("relay:high=0,low=1", "greater"),
        ("pi-step:Ti=0", "Ti"),
        ("p-step:step=0", "step= must be non-zero"),
        ("pi-step:Kc=0,Ti=1", "Kc= must be non-zero"),
        ("p-step:Kc=0", "Kc= must be non-zero"),
        ("prbs:seed=-1", "seed= must be >= 0"),
        ("p-step:setpoint=1,step=1", "not both"),
        ("sweep:omegas=1 -2", "omegas"),
        ("warp", "unknown experiment"),
        ("step:height=1", "unknown parameter"),
    ],
)
def test_bad_experiment_specs(spec: str, fragment: str) -> None:
    with pytest.raises(SpecError, match=fragment):
        experiment_from_spec(spec)


def test_pid_proportional_integral_and_filtered_derivative() -> None:
    """One sample by hand: u = u0 + Kc(b·r − y) + I + D with backward-difference D."""
    settings = PIDSettings(Kc=2.0, Ti=4.0, Td=1.0, N=10.0, b=0.5)
    pid = DiscretePID(settings, 0.1, bias=1.0)
    first = pid.update(r=1.0, y=0.0)
    assert first == pytest.approx(1.0 + 2.0 * 0.5)  # no derivative kick (c = 0), I starts at 0
    second = pid.update(r=1.0, y=0.2)
    integral = 2.0 * 0.1 / 4.0 * 1.0
    ad, bd = 1.0 / (1.0 + 1.0), 2.0 * 1.0 * 10.0 / (1.0 + 1.0)
    derivative = ad * 0.0 + bd * (-0.2 - 0.0)
    assert second == pytest.approx(1.0 + 2.0 * (0.5 - 0.2) + integral + derivative)


def test_anti_windup_recovers_quickly_after_saturation() -> None:
    """With back-calculation the integral stops growing while the output is saturated."""
    pid = DiscretePID(PIDSettings(Kc=1.0, Ti=1.0), 0.1, output_min=0.0, output_max=1.0)
    for _ in range(500):
        pid.update(r=10.0, y=0.0)
    assert pid.integral < 5.0  # without tracking it would be 500 · 0.1 · 10 = 500
    # Once the error reverses the output leaves the upper limit within a few samples.
    outputs = [pid.update(r=0.0, y=0.5) for _ in range(20)]
    assert min(outputs) < 1.0 and outputs.index(min(outputs)) < 20


def test_bumpless_manual_to_automatic_transfer() -> None:
    pid = DiscretePID(PIDSettings(Kc=3.0, Ti=2.0), 0.1, bias=0.0)
    pid.set_manual(4.2)
    assert pid.update(r=1.0, y=0.3) == 4.2
    pid.set_automatic(r=1.0, y=0.3)
    assert pid.update(r=1.0, y=0.3) == pytest.approx(4.2, abs=1e-12)


def test_invalid_settings() -> None:
    with pytest.raises(TuningError):
        PIDSettings(Kc=1.0, Ti=-1.0)
    with pytest.raises(TuningError):
        PIDSettings(Kc=float("nan"))
