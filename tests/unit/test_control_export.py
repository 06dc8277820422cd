"""The python-control script exported for a model: exact rational part and dead time, and a
Padé ``G`` whose delay phase error is what the docstring says.

Reference values: the engine's exact ``frequency_response`` (rational part × e^{-jωd}); the
rational part must agree to rounding (1e-12 relative: the coefficients are written with
repr). The Padé phase error bound 1e-4 rad up to ω·d = 3.5 is the measured figure quoted in
``EXPORT_PADE_ORDER``'s comment; a Padé approximant is all-pass, so its gain error is rounding.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from engine.models import (
    EXPORT_PADE_ORDER,
    FOPDT,
    IPDT,
    SOPDT,
    DelayedTransferFunction,
    SOPDTZeta,
    control_source,
    frequency_response,
)

MODELS = [
    FOPDT(K=1.1, tau=0.6, d=0.26),
    SOPDT(K=-2.0, tau1=3.0, tau2=0.7, d=1.3),
    SOPDTZeta(K=0.5, tau=1.2, zeta=0.4, d=0.1),
    IPDT(K=0.3, d=2.0),
    DelayedTransferFunction(num=(1.0, 2.0), den=(1.0, 3.0, 5.0), d=0.0),
]


def run_script(model: Any) -> dict[str, Any]:
    namespace: dict[str, Any] = {}
    exec(control_source(model, 'FOPDT by "two-point", experiment 1'), namespace)
    return namespace


def response(system: Any, omega: np.ndarray) -> np.ndarray:
    return np.asarray(system(1j * omega)).reshape(-1)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: type(m).__name__)
def test_rational_part_and_dead_time_are_exact(model: Any) -> None:
    script = run_script(model)
    assert script["DEAD_TIME"] == model.dead_time
    omega = np.logspace(-2, 1.5, 60)
    exact = frequency_response(model, omega)
    rebuilt = response(script["G_rational"], omega) * np.exp(-1j * omega * model.dead_time)
    np.testing.assert_allclose(rebuilt, exact, rtol=1e-12)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: type(m).__name__)
def test_pade_g_within_the_stated_phase_error(model: Any) -> None:
    script = run_script(model)
    d = model.dead_time
    omega = np.linspace(0.01, 3.5 / d, 400) if d > 0.0 else np.logspace(-2, 1, 50)
    exact = frequency_response(model, omega)
    pade = response(script["G"], omega)
    np.testing.assert_allclose(np.abs(pade), np.abs(exact), rtol=1e-9)
    phase_error = np.abs(np.angle(pade / exact))
    assert phase_error.max() < 1e-4
    assert script["with_pade"].__defaults__ == (EXPORT_PADE_ORDER,)


def test_the_title_cannot_break_the_script() -> None:
    source = control_source(FOPDT(K=1.0, tau=1.0, d=0.5), 'end """ here\nand a second line')
    namespace: dict[str, Any] = {}
    exec(source, namespace)
    assert namespace["DEAD_TIME"] == 0.5
