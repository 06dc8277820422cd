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


def test_an_emulator_after_global_options_is_judged_as_serving(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """``tdid --session X emulate tclab --link FIFO --link nan`` serves on ``nan`` until Ctrl+C
    (the last --link wins), as an emulator should: not a command blocked on the FIFO (a false
    finding of the judge, seed 5, which only looked for ``emulate`` first)."""
    import signal
    import time

    from tdid_tui import cli

    def serving_main(argv: list[str]) -> int:
        # serves until the fuzzer's Ctrl+C (SIGINT), then stops cleanly, like an emulator
        deadline = time.monotonic() + 10.0
        try:
            while time.monotonic() < deadline:
                signal.pause()
        except KeyboardInterrupt:
            return 0
        return 1

    workspace = Workspace.make(tmp_path)
    monkeypatch.setattr(cli, "main", serving_main)
    argv = ["--session", "x", "emulate", "tclab", "--link", str(workspace.fifo), "--link", "nan"]
    outcome = run_case(argv, workspace, timeout=3.0)
    assert outcome.interrupted and outcome.problem is None
