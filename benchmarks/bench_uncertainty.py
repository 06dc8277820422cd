"""Cost of the parameter-uncertainty bootstrap (engine.identification.uncertainty) per method.

Each registered method runs on its proper experiment recorded at 10 000 samples with 1 % noise
(the records of ``bench_identification``'s timing table: the thesis's e^{-s}/(1+s), SOPDT and
IPDT plants as the method's structure needs), then :func:`method_uncertainty` with its default
replicate count. Reported: wall time of the bootstrap (target about 1 s for every non-PEM method),
replicates, failures, the noise pool and block length, and the relative spread of τ (or the
first time parameter) and d. PEM and the frequency fits return their Jacobian errors by default
(instant); their bootstrap is timed with a few replicates for scale.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # see benchmarks/__main__.py

import argparse
import time

from benchmarks.bench_identification import long_records
from engine.errors import TdidValueError
from engine.identification import load_all
from engine.identification.base import identify
from engine.identification.uncertainty import default_replicates, method_uncertainty

TARGET_SECONDS = 1.0


def _relative(
    uncertainty_std: dict[str, float], estimate: dict[str, float], names: tuple[str, ...]
) -> str:
    for name in names:
        if name in uncertainty_std and estimate.get(name):
            return f"{100.0 * uncertainty_std[name] / abs(estimate[name]):6.2f}"
    return "     -"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a few representative methods")
    parser.add_argument("--methods", default="", help="comma-separated method ids (default all)")
    args = parser.parse_args(argv)
    methods = dict(load_all())
    if args.methods:
        wanted = set(args.methods.split(","))
        methods = {k: v for k, v in methods.items() if k in wanted}
    elif args.quick:
        quick = (
            "two-point",
            "zn-tangent",
            "moments",
            "freq-sopdt",
            "yuwana-seborg",
            "suganda",
            "relay-yu-sopdt",
            "pem-fopdt",
        )
        methods = {k: v for k, v in methods.items() if k in quick}
    print(
        f"Bootstrap on 10 000 samples, 1 % noise, default replicates (target {TARGET_SECONDS:g} s)"
    )
    header = (
        f"{'method':<20}{'experiment':<10}{'source':<10}{'n':>4}{'fail':>5}{'pool':>10}"
        f"{'L':>4}{'τ σ %':>8}{'d σ %':>8}{'s':>7}  ok"
    )
    print(header)
    for method_id, kind, data in long_records(methods):
        try:
            result = identify(method_id, data)
        except TdidValueError as error:
            print(f"{method_id:<20}{kind:<10}identification failed: {error}")
            continue
        pem_like = bool(result.parameter_std)
        runs: list[tuple[str, int | None]] = [("auto", None)]
        if pem_like:
            runs.append(("bootstrap", 3))
        for source, replicates in runs:
            start = time.perf_counter()
            uncertainty = method_uncertainty(
                method_id, data, result, source=source, replicates=replicates, seed=1
            )
            seconds = time.perf_counter() - start
            noise = uncertainty.noise
            pool = noise.source if noise is not None else "-"
            block = str(noise.block_length) if noise is not None else "-"
            count = uncertainty.replicates if uncertainty.source == "bootstrap" else 0
            target = TARGET_SECONDS if uncertainty.source == "jacobian" or not pem_like else None
            ok = "-" if target is None else ("yes" if seconds <= 1.2 * target else "NO")
            print(
                f"{method_id:<20}{kind:<10}{uncertainty.source:<10}{count:>4}"
                f"{uncertainty.failures:>5}{pool:>10}{block:>4}"
                f"{_relative(uncertainty.std, uncertainty.estimate, ('tau', 'tau1', 'Pu'))}  "
                f"{_relative(uncertainty.std, uncertainty.estimate, ('d',))}"
                f"{seconds:>7.2f}  {ok}"
            )
    print(
        "\nDefault replicates: "
        + ", ".join(
            f"{name} {default_replicates(name)}"
            for name in ("two-point", "relay-yu-fopdt", "suganda")
        )
        + " (step/pulse/sweep, relay, closed-loop step methods)"
    )


if __name__ == "__main__":
    main()
