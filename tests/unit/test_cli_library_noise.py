"""A refused record prints one line and nothing of the libraries' own (the CLI's rule).

The case: a sweep record whose output never moved, fitted by the frequency method. The fit's
gain vanishes and the method refuses the model (it fits worse than the record's mean); before
the model's state space was built by tdid, ``scipy.signal.tf2ss`` first printed its
"Badly conditioned filter coefficients" warning, with a file path, to stderr. Run in a fresh
interpreter, as an operator's shell would, because pytest captures warnings in-process.
"""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from tdid_tui.cli import main

ROOT = Path(__file__).resolve().parents[2]
SWEEP = "sweep:amplitude=0.25,omegas=0.2 1 3,offset=0,cycles=3,settle=1"


def tdid_in_a_shell(
    *arguments: str, python_options: tuple[str, ...] = ()
) -> subprocess.CompletedProcess[str]:
    """``tdid ARGUMENTS`` in a fresh interpreter, its stdout and stderr as text."""
    return subprocess.run(
        [sys.executable, *python_options, "-m", "tdid_tui.cli", *arguments],
        cwd=ROOT, capture_output=True, text=True, check=False,
    )  # fmt: skip


@pytest.mark.integration
def test_a_refused_fit_prints_one_line_and_no_library_warning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = tmp_path / "sweep.csv"
    args = ["simulate", "--plant", "fopdt:K=1,tau=1,d=0.5", "--experiment", SWEEP]
    assert main([*args, "--dt", "0.02", "--csv", str(csv)]) == 0
    capsys.readouterr()
    header, *rows = csv.read_text().splitlines()
    columns = header.split(",")
    table = np.array([[float(v) for v in row.split(",")] for row in rows])
    table[:, columns.index("y")] = 0.3  # the output never moved
    flat = tmp_path / "flat.csv"
    np.savetxt(flat, table, delimiter=",", header=header, comments="", fmt="%.10g")
    result = tdid_in_a_shell("identify", "--method", "freq-fopdt", "--csv", str(flat),
                             "--experiment", SWEEP)  # fmt: skip
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1, result.stderr
    assert "fits the record worse than the record's mean" in result.stderr
    assert "Warning" not in result.stderr and result.stdout == ""


def test_a_small_scale_numerator_is_kept_whole_and_quietly() -> None:
    """tf2ss drops leading numerator coefficients below 1e-14 (here the zero's s-term of a
    model in small units) and warns; the realisation tdid builds keeps it: C = num[1:] after
    dividing by den[0] = 1 and D = 0 for this strictly proper model."""
    from engine.simulation import controller_canonical_form

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, _, c_vec, d_term = controller_canonical_form(
            np.array([1e-15, 3e-15]), np.array([1.0, 2.0, 1.0])
        )
    assert list(c_vec) == [1e-15, 3e-15] and d_term == 0.0


@pytest.mark.integration
def test_an_overflowing_simulated_plant_ends_in_one_line(tmp_path: Path) -> None:
    """A schedule level of −1e308 on a simulated FOPDT without a lower input limit (found by the
    CLI fuzzer): the state overflows to −inf, which the runner refuses ("the plant output is not
    a number"); numpy's overflow warning came first. ``-W always``: every warning is shown."""
    result = tdid_in_a_shell(
        "schedule", "--plant", "fopdt:K=2,tau=1,d=0.5,umax=10", "--levels", "3 -1e308",
        "--step", "1", "--settle", "5", "--record", "5", "--dt", "0.1", "--fast", "--json",
        "--session", str(tmp_path / "s.tdid"), python_options=("-W", "always"),
    )  # fmt: skip
    assert result.stderr.count("\n") == 1, result.stderr
    assert "the plant output is not a number" in result.stderr
