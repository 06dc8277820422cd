"""Module budgets of the headless commands (conventions §23, harlequin's import hygiene test):
a command imports what it needs and not what other commands need, checked in a fresh
interpreter. No timings here; ``benchmarks/bench_cli_startup.py`` measures them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: Top-level packages or modules no headless command needs: the console, the emulators' and the
#: loop links' event loop and libraries, python-control (only the exported script uses it).
NEVER = ("textual", "rich", "asyncio", "asyncua", "pymodbus", "control")

BUDGETS: dict[str, tuple[list[str], tuple[str, ...]]] = {
    # what ``tdid --version`` must not import: anything numerical
    "version": (["--version"], (*NEVER, "numpy", "scipy", "engine.tuning")),
    "methods": (["methods", "--json"], (*NEVER, "scipy", "engine.tuning", "drivers", "sessions")),
    "rules": (["rules", "--json"], (*NEVER, "scipy", "engine.identification.pem", "drivers")),
    "tune --help": (["tune", "--help"], (*NEVER, "scipy", "drivers", "sessions")),
    # an ultimate point has no loop to simulate, so its suggestions need no scipy
    "tune": (
        ["tune", "--model", "ultimate:Ku=3.3,Pu=1.5", "--json"],
        (*NEVER, "scipy", "drivers", "sessions", "engine.planning", "tdid_tui.commands.emulate"),
    ),
    # a model's loops are filtered by scipy.linalg's LAPACK and integrated by numpy: of scipy
    # only scipy.optimize (the optimum, the margins' roots) and what it brings, not
    # scipy.signal (~0.6 s, with the scipy.stats and scipy.integrate it imports)
    "tune fopdt": (
        ["tune", "--model", "fopdt:K=1,tau=1,d=0.3", "--json"],
        (*NEVER, "scipy.signal", "scipy.integrate", "scipy.stats", "drivers", "sessions"),
    ),
}


@pytest.mark.integration
@pytest.mark.parametrize("name", sorted(BUDGETS))
def test_command_stays_inside_its_module_budget(name: str) -> None:
    arguments, forbidden = BUDGETS[name]
    code = (
        "import sys\n"
        "from tdid_tui import cli\n"
        "try:\n"
        f"    code = cli.main({arguments!r})\n"
        "except SystemExit as exit:\n"
        "    code = exit.code\n"
        "assert code in (0, None), code\n"
        f"forbidden = {forbidden!r}\n"
        "bad = sorted(m for m in sys.modules if any(m == f or m.startswith(f + '.')"
        " for f in forbidden))\n"
        "sys.stderr.write(','.join(bad))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    assert result.stderr.strip() == "", f"tdid {' '.join(arguments)} imported {result.stderr}"
