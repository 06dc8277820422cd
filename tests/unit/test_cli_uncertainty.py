"""``tdid identify --uncertainty``: the parameters' spread in the text and JSON outputs.

Reference values: the CLI must print what ``engine.identification.uncertainty`` gives for the
same record and seed (that estimator is checked against brute Monte Carlo in
test_uncertainty.py), so the JSON comparison is exact; the noise-free case must give a spread
of zero to rounding, since every bootstrap replicate is then the model's own response.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from engine.data import ExperimentData, read_csv
from engine.experiments import experiment_from_spec
from engine.identification import identify
from engine.identification.uncertainty import method_uncertainty
from tdid_tui import cli

SPEC = "step:amplitude=1,start=1"


def simulate(tmp_path: Path, plant: str) -> Path:
    csv = tmp_path / "s.csv"
    args = ["simulate", "--plant", plant, "--experiment", SPEC, "--duration", "6"]
    assert cli.main([*args, "--dt", "0.02", "--csv", str(csv)]) == 0
    return csv


def identify_args(csv: Path, *extra: str) -> list[str]:
    return ["identify", "--method", "two-point", "--csv", str(csv), "--experiment", SPEC, *extra]


def test_json_carries_the_engines_bootstrap(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = simulate(tmp_path, "pt326:seed=3")
    capsys.readouterr()
    assert cli.main(identify_args(csv, "--uncertainty", "--replicates", "30", "--json")) == 0
    payload = json.loads(capsys.readouterr().out)
    t, r, u, y = read_csv(csv)
    data = ExperimentData(t=t, r=r, u=u, y=y, experiment=experiment_from_spec(SPEC))
    result = identify("two-point", data)
    reference = method_uncertainty("two-point", data, result, replicates=30)
    assert payload["uncertainty"]["std"] == pytest.approx(reference.std, rel=1e-12)
    assert payload["uncertainty"]["replicates"] == 30
    assert payload["uncertainty"]["source"] == "bootstrap"
    # The contract's fields are still there (the key is additive).
    assert {"method", "model", "fit", "warnings"} <= set(payload)


def test_text_shows_each_parameter_with_its_spread(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = simulate(tmp_path, "fopdt:K=1,tau=1,d=0.5")
    capsys.readouterr()
    assert cli.main(identify_args(csv, "--uncertainty", "--replicates", "10")) == 0
    out = capsys.readouterr().out
    (line,) = [line for line in out.splitlines() if line.startswith("spread:")]
    # Noise-free data: every replicate is the model itself, so the spread is zero to rounding.
    spreads = dict(re.findall(r"(\w+)±([-\d.e+]+) \[", line))
    assert set(spreads) == {"K", "tau", "d"}
    assert all(abs(float(value)) < 1e-12 for value in spreads.values())
    assert "bootstrap, 10 of 10 replicates" in line


def test_too_few_replicates_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = simulate(tmp_path, "pt326:seed=3")
    capsys.readouterr()
    assert cli.main(identify_args(csv, "--uncertainty", "--replicates", "1")) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--replicates must be at least 2" in err
