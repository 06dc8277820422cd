"""The seeded CLI mutation fuzzer (tests/support/cli_fuzz.py), bounded, in the normal test suite.

Every command's valid lines, then mutations of them, run in-process; a case must exit 0/1/2,
raise nothing out of ``main``, print no traceback, give one stderr line on exit 2 and stop on
Ctrl+C (sent at a 3-s timeout). ``make fuzz`` runs the same with more cases.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.support.cli_fuzz import Workspace, fuzz, run_case


@pytest.mark.parametrize("seed", [1, 2])
def test_mutated_command_lines_exit_cleanly(seed: int) -> None:
    report = fuzz(seed=seed, count=70, timeout=3.0)
    assert report.cases == 70
    assert sum(report.codes[code] for code in (0, 1, 2)) >= 60  # the cases really ran
    problems = report.problems
    assert not problems, "\n".join(
        f"{o.kind}: tdid {o.argv!r}\n{o.stderr[-2000:]}" for o in problems[:5]
    )


def test_a_printed_library_warning_is_a_finding(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """The judge sees what an operator's terminal shows: a warning a library emits inside
    ``main`` is printed to the case's stderr (pytest would otherwise capture it) and flagged,
    even on exit 0; without one the same case passes."""
    import warnings

    from tdid_tui import cli

    def noisy_main(argv: list[str]) -> int:
        warnings.warn("Badly conditioned filter coefficients", UserWarning, stacklevel=1)
        return 0

    workspace = Workspace.make(tmp_path)
    monkeypatch.setattr(cli, "main", noisy_main)
    outcome = run_case(["methods"], workspace, timeout=3.0)
    assert outcome.kind == "a Python warning printed"
    assert "UserWarning: Badly conditioned" in outcome.stderr
    monkeypatch.setattr(cli, "main", lambda argv: 0)
    assert run_case(["methods"], workspace, timeout=3.0).problem is None
