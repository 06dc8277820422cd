"""Cold start of the command line: ``tdid tune --json`` and ``tdid methods``, and what of
``tdid tune`` is importing and what is computing.

Issue 14 target: ``tdid tune`` under 0.5 s cold. Each figure is the median of N fresh
``python -m tdid_tui.cli`` processes (wall time, so it includes the interpreter's own start).
The split runs in one fresh process: the imports ``tdid tune`` needs (the parser, the rule
registry, the metrics and the scipy.optimize they import when first called),
then the suggestions with their metrics for one FOPDT (63 rules, each closed loop simulated and
its margins computed), as the JSON needs them and as the table does (without the Ms <= 2.0
optimum it does not show). An ultimate point has no loop to simulate and imports no scipy.
The floors are what any ``tdid tune`` that computes these figures pays before its own first
line: the interpreter, numpy, and scipy.optimize (the optimum's SLSQP and the margins' roots;
it brings scipy.linalg, whose LAPACK filters the loops). scipy.signal, which ``tdid tune``
imported until its loops were filtered by LAPACK, is shown for comparison.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODEL = "fopdt:K=1,tau=1,d=0.3"

SPLIT_SCRIPT = f"""
import time
start = time.perf_counter()
from tdid_tui import cli
parser = cli.build_parser("tune")
from engine.tuning.evaluation import tuning_report_with_metrics
from tdid_tui.commands.tuning import tuning_input_from_spec
import scipy.optimize  # the metrics import it on their first call
imported = time.perf_counter()
tuning_report_with_metrics(tuning_input_from_spec({MODEL!r}), second_optimum=SECOND)
computed = time.perf_counter()
print(f"{{imported - start:.4f}} {{computed - imported:.4f}}")
"""


def _environment() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def cold_command(arguments: list[str], repeats: int) -> list[float]:
    """Wall times of ``repeats`` fresh ``tdid ARGUMENTS`` processes, seconds."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "tdid_tui.cli", *arguments],
            cwd=ROOT,
            env=_environment(),
            check=True,
            stdout=subprocess.DEVNULL,
        )
        times.append(time.perf_counter() - start)
    return times


FLOOR_IMPORTS = "import numpy, scipy.optimize"


def cold_code(code: str, repeats: int) -> list[float]:
    """Wall times of ``repeats`` fresh ``python -c CODE`` processes, seconds."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_environment(), check=True)
        times.append(time.perf_counter() - start)
    return times


def split(repeats: int, second_optimum: bool = True) -> tuple[float, float]:
    """Median (import, compute) seconds of ``tdid tune`` in fresh processes; with
    ``second_optimum`` as for ``--json``, without it as for the table."""
    imports, computes = [], []
    script = f"SECOND = {second_optimum}\n{SPLIT_SCRIPT}"
    for _ in range(repeats):
        out = subprocess.run(
            [sys.executable, "-c", script],
            cwd=ROOT,
            env=_environment(),
            check=True,
            capture_output=True,
            text=True,
        ).stdout.split()
        imports.append(float(out[0]))
        computes.append(float(out[1]))
    return statistics.median(imports), statistics.median(computes)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="3 runs each instead of 7")
    args = parser.parse_args(argv)
    repeats = 3 if args.quick else 7
    for label, arguments in (
        ("tdid --version", ["--version"]),
        ("tdid methods", ["methods"]),
        ("tdid rules", ["rules"]),
        (f"tdid tune --model {MODEL} --json", ["tune", "--model", MODEL, "--json"]),
        (f"tdid tune --model {MODEL}", ["tune", "--model", MODEL]),
        ("tdid tune --model ultimate:Ku=3.3,Pu=1.5", ["tune", "--model", "ultimate:Ku=3.3,Pu=1.5"]),
    ):
        times = cold_command(arguments, repeats)
        print(
            f"{label:<48} median {statistics.median(times):.3f} s "
            f"(min {min(times):.3f}, max {max(times):.3f}, n={repeats})"
        )
    for label, second in (("--json", True), ("table", False)):
        imported, computed = split(repeats, second)
        print(
            f"tdid tune split ({label}): import {imported:.3f} s, "
            f"suggestions with metrics {computed:.3f} s"
        )
    # The floor of any tune that computes its metrics: the interpreter and the libraries they
    # need (numpy, scipy.optimize for the optimum and the margins); scipy.signal for comparison.
    for label, code in (
        ("python", "pass"),
        ("python + numpy", "import numpy"),
        ("python + numpy + scipy.optimize", FLOOR_IMPORTS),
        ("python + numpy + scipy.signal (not imported)", "import numpy, scipy.signal"),
    ):
        times = cold_code(code, repeats)
        print(f"floor: {label:<49} median {statistics.median(times):.3f} s")
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs)")


if __name__ == "__main__":
    main()
