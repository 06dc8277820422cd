"""A seeded mutation fuzzer of the ``tdid`` command line (issue 12, item 11).

Valid command lines of every command are mutated (numbers to extremes, NaN, ±inf, negatives
and words; spec values the same, keys dropped or doubled, markup and control characters; paths
to a directory, a FIFO, a missing file, ``/dev/null``; flags dropped, doubled, unknown) and each
is run in-process through :func:`tdid_tui.cli.main` with stdout and stderr captured. A case
passes when the exit code is 0, 1 or 2, nothing was raised out of ``main``, stderr holds no
traceback or Python warning (each case shows every warning, as a fresh shell would once, and
pytest's own capture would hide), an exit 2 gives exactly one stderr line, an exit 1 gives
lines that all start with ``tdid`` and the case ended within its timeout, or within a grace
period after the Ctrl+C (SIGINT) sent at its timeout: a long legitimate run (``--duration
1e5``) or an emulator serving must stop on Ctrl+C like any other command; one that ignores it
is a hang.

The test suite runs a bounded, seeded sample (``test_cli_fuzz.py``); ``make fuzz`` runs more:
``python tests/support/cli_fuzz.py --cases 3000 --seed 1``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import random
import re
import signal
import sys
import tempfile
import traceback
import warnings
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import TextIO

NUMBERS = ("0", "-1", "-0", "nan", "inf", "-inf", "1e308", "-1e308", "1e-308", "5e-324",
           "1e15", "1e5", "1e-9", "abc", "", "0x10", "1_0", " 3 ")  # fmt: skip
TEXTS = ("", "[/b]", "\x1b]0;pwned\x07", "a" * 5000, "é", ":", ",", "=", "kind:=,=", "\x00")


@dataclass
class Workspace:
    """Files the seed command lines refer to (made once per fuzz run)."""

    root: Path
    csv: Path
    session: Path
    directory: Path
    fifo: Path
    missing: Path

    @classmethod
    def make(cls, root: Path) -> Workspace:
        from tdid_tui.cli import main

        csv, session = root / "step.csv", root / "s.tdid"
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            assert main(["simulate", "--plant", "fopdt:K=2,tau=1,d=0.5", "--experiment",
                         "step:amplitude=1,start=1", "--duration", "10", "--dt", "0.05",
                         "--csv", str(csv)]) == 0  # fmt: skip
            assert main(["run", "--plant", "fopdt:K=2,tau=1,d=0.5", "--experiment",
                         "step:amplitude=1,start=1", "--duration", "10", "--dt", "0.05",
                         "--fast", "--session", str(session)]) == 0  # fmt: skip
        directory = root / "a-directory"
        directory.mkdir()
        fifo = root / "a-fifo"
        os.mkfifo(fifo)
        return cls(root, csv, session, directory, fifo, root / "missing" / "x")

    def outputs(self, name: str) -> str:
        """A fresh output path (each case writes its own)."""
        return str(self.root / "out" / name)


def seeds(ws: Workspace) -> list[list[str]]:
    """One or more valid command lines of every command."""
    step = "step:amplitude=1,start=1"
    out = ws.outputs
    return [
        ["simulate", "--plant", "fopdt:K=2,tau=1,d=0.5", "--experiment", step, "--duration",
         "5", "--dt", "0.05", "--csv", out("sim.csv")],
        ["simulate", "--plant", "sopdt:K=1,tau1=2,tau2=0.5,d=1", "--experiment",
         "sweep:amplitude=0.25,omegas=0.5 1,offset=0.3,cycles=2,settle=1", "--dt", "0.05",
         "--csv", out("sweep.csv")],
        ["run", "--plant", "fopdt:K=2,tau=1,d=0.5,noise=0.01,seed=3", "--experiment", step,
         "--duration", "5", "--dt", "0.05", "--fast", "--session", out("run.tdid"),
         "--max-duration", "4", "--output-high", "5", "--input-max", "2"],
        ["export", "--session", str(ws.session), "--experiment", "1", "--csv", out("e.csv")],
        ["identify", "--method", "two-point", "--csv", str(ws.csv), "--experiment", step,
         "--json"],
        ["identify", "--method", "pem-fopdt", "--session", str(ws.session), "--experiment",
         "1", "--uncertainty", "--replicates", "3", "--seed", "1"],
        ["validate", "--model", "fopdt:K=2,tau=1,d=0.5", "--csv", str(ws.csv), "--experiment",
         step, "--json"],
        ["schedule", "--plant", "fopdt:K=2,tau=1,d=0.5,umax=10", "--levels", "2 4", "--step",
         "1", "--settle", "5", "--record", "5", "--dt", "0.1", "--fast", "--json",
         "--session", out("sch.tdid")],
        ["report", "--session", str(ws.session), "--out", out("r.md")],
        ["methods", "--json"],
        ["tune", "--model", "fopdt:K=2,tau=1,d=0.5", "--json"],
        ["tune", "--model", "ultimate:Ku=3.3,Pu=1.5"],
        ["rules", "--json"],
        ["emulate", "tclab", "--link", out("tc")],
    ]


def _mutate_number(rng: random.Random) -> str:
    return rng.choice(NUMBERS)


def _mutate_spec(rng: random.Random, spec: str) -> str:
    kind, _, rest = spec.partition(":")
    pairs = [p for p in rest.split(",") if p] if rest else []
    choice = rng.randrange(7)
    if choice == 0 and pairs:  # a value to an extreme
        i = rng.randrange(len(pairs))
        key = pairs[i].partition("=")[0]
        pairs[i] = f"{key}={_mutate_number(rng)}"
    elif choice == 1 and pairs:  # drop a key
        pairs.pop(rng.randrange(len(pairs)))
    elif choice == 2 and pairs:  # double a key
        pairs.append(rng.choice(pairs))
    elif choice == 3:  # an unknown key or a junk one
        pairs.append(rng.choice(["bogus=1", "=1", "K", "seed=-1", "noise=1e308", "d=1e15"]))
    elif choice == 4:
        kind = rng.choice(["", "nope", kind.upper(), kind + "x", "[/b]", "pt326-dcon", "tclab"])
    elif choice == 5:
        return rng.choice(TEXTS)
    else:
        pairs = [f"{p.partition('=')[0]}={rng.choice(TEXTS)}" for p in pairs]
    return kind + (":" + ",".join(pairs) if pairs or rest else "")


def _mutate_path(rng: random.Random, ws: Workspace) -> str:
    return str(rng.choice([ws.directory, ws.fifo, ws.missing, Path("/dev/null"), ws.session,
                           ws.csv, ws.root / "out" / "new.x", Path("")]))  # fmt: skip


SPEC_FLAGS = ("--plant", "--experiment", "--model")
PATH_FLAGS = ("--csv", "--session", "--out", "--link")
#: Real time for simulated plants would be a long run, not a hang: never dropped.
KEPT = ("--fast",)


def mutate(rng: random.Random, argv: list[str], ws: Workspace) -> list[str]:
    """One to three mutations of a valid command line."""
    argv = list(argv)
    for _ in range(rng.randint(1, 3)):
        flags = [i for i, a in enumerate(argv) if a.startswith("--") and a not in KEPT]
        choice = rng.randrange(10)
        valued = [i for i in flags if i + 1 < len(argv) and not argv[i + 1].startswith("--")]
        if choice <= 4 and valued:
            i = rng.choice(valued)
            flag = argv[i]
            if flag in SPEC_FLAGS:
                argv[i + 1] = _mutate_spec(rng, argv[i + 1])
            elif flag in PATH_FLAGS:
                argv[i + 1] = _mutate_path(rng, ws)
            elif flag == "--levels":
                argv[i + 1] = " ".join(_mutate_number(rng) for _ in range(rng.randint(0, 3)))
            else:
                argv[i + 1] = _mutate_number(rng)
        elif choice == 5 and flags:  # drop a flag (and its value)
            i = rng.choice(flags)
            del argv[i : i + (2 if i in valued else 1)]
        elif choice == 6 and valued:  # double a flag with another value
            i = rng.choice(valued)
            argv += [argv[i], _mutate_number(rng)]
        elif choice == 7:
            argv.append(rng.choice(["--bogus", "--", "-x", "--json", "--help", "--readiness",
                                    "--max-lateness", "--dt"]))  # fmt: skip
            if argv[-1] in ("--readiness", "--max-lateness", "--dt"):
                argv.append(_mutate_number(rng))
        elif choice == 8 and argv:  # the experiment number or the method id
            for i, a in enumerate(argv[:-1]):
                if a in ("--method", "--experiment") and not argv[i + 1].count(":"):
                    argv[i + 1] = rng.choice(["0", "-1", "99", "nope", "", "1e3", "two-point"])
        else:
            argv.insert(0, rng.choice(["--plant", "--session"]))
            argv.insert(1, rng.choice(TEXTS))
    return argv


class CaseTimeout(BaseException):
    """The case ignored Ctrl+C: a hang."""


#: Seconds a case has to end after its Ctrl+C.
GRACE = 5.0


class _Alarm:
    """At the timeout, Ctrl+C (SIGINT, what an operator would press); a grace period later,
    :class:`CaseTimeout`. A long legitimate run that stops on Ctrl+C is not a hang."""

    def __init__(self) -> None:
        self.interrupted = False

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        if self.interrupted:
            raise CaseTimeout
        self.interrupted = True
        signal.setitimer(signal.ITIMER_REAL, GRACE)
        signal.raise_signal(signal.SIGINT)


@dataclass
class Outcome:
    argv: list[str]
    code: int | None
    stdout: str
    stderr: str
    problem: str | None = None  # None: the case passed
    kind: str | None = None  # the class of the problem, for counting
    interrupted: bool = False  # still running at the timeout: sent Ctrl+C


#: How Python prints a warning: ``path.py:LINE: SomeWarning: text``.
PYTHON_WARNING = re.compile(r"\.py:\d+: \w*Warning: ")


def _print_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: TextIO | None = None,
    line: str | None = None,
) -> None:
    """Python's own warning format, to the (redirected) stderr of the case."""
    sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def run_case(argv: list[str], ws: Workspace, timeout: float) -> Outcome:
    """Run ``tdid argv`` in-process and judge it."""
    from tdid_tui.cli import main

    (ws.root / "out").mkdir(exist_ok=True)
    out, err = io.StringIO(), io.StringIO()
    # an emulator serves until Ctrl+C; mutations may put global options before its name
    serving = "emulate" in argv
    code: int | None = None
    raised: str | None = None
    alarm = _Alarm()
    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, min(0.5, timeout) if serving else timeout)
    try:
        with (
            contextlib.redirect_stdout(out),
            contextlib.redirect_stderr(err),
            warnings.catch_warnings(),
        ):
            # every warning printed to the case's stderr, as the operator's terminal gets it
            warnings.simplefilter("always")
            warnings.showwarning = _print_warning
            try:
                code = main(argv)
            except SystemExit as exit_:  # argparse's --help
                code = exit_.code if isinstance(exit_.code, int) else 2
    except CaseTimeout:
        raised = "timeout"
    except BaseException as error:  # anything out of main is the finding
        frame = traceback.extract_tb(error.__traceback__)[-1]
        raised = f"{type(error).__name__} at {Path(frame.filename).name}:{frame.lineno}"
        err.write(traceback.format_exc())
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)
    outcome = Outcome(argv, code, out.getvalue(), err.getvalue())
    lines = [line for line in outcome.stderr.splitlines() if line.strip()]
    outcome.interrupted = alarm.interrupted
    if raised == "timeout":
        outcome.problem, outcome.kind = "hang", f"hang, Ctrl+C ignored: {argv[0] if argv else ''}"
    elif alarm.interrupted and not serving and str(ws.fifo) in argv:
        # Ended by Ctrl+C, but a FIFO should have been refused at once (regular files only).
        outcome.problem, outcome.kind = "blocks", "blocks on a FIFO until Ctrl+C"
    elif raised is not None:
        outcome.problem, outcome.kind = "traceback", raised
    elif "Traceback" in outcome.stderr:
        outcome.problem, outcome.kind = "traceback", "traceback printed"
    elif PYTHON_WARNING.search(outcome.stderr):
        outcome.problem, outcome.kind = "warning", "a Python warning printed"
    elif code not in (0, 1, 2):
        outcome.problem, outcome.kind = "exit code", f"exit {code}"
    elif code == 2 and len(lines) != 1:
        outcome.problem, outcome.kind = "not one line", f"{len(lines)} lines on exit 2"
    elif code == 1 and (not lines or not all(line.startswith("tdid") for line in lines)):
        outcome.problem, outcome.kind = "not one line", "exit 1 without a tdid line"
    return outcome


@dataclass
class Report:
    cases: int = 0
    codes: Counter[int | None] = field(default_factory=Counter)
    problems: list[Outcome] = field(default_factory=list)
    interrupted: int = 0

    def kinds(self) -> Counter[str]:
        return Counter(o.kind or "" for o in self.problems)


def cases(seed: int, count: int, ws: Workspace) -> Iterator[list[str]]:
    rng = random.Random(seed)
    base = seeds(ws)
    for i in range(count):
        line = base[i % len(base)]
        yield line if i < len(base) else mutate(rng, line, ws)


def fuzz(seed: int, count: int, timeout: float = 20.0, root: Path | None = None) -> Report:
    """Run ``count`` cases (the seeds first, unmutated) in a fresh workspace, which is also the
    working directory: a mutated value such as ``inf`` used as a file name lands there."""
    report = Report()
    with tempfile.TemporaryDirectory() as scratch, contextlib.chdir(scratch):
        ws = Workspace.make(root or Path(scratch))
        for argv in cases(seed, count, ws):
            outcome = run_case(argv, ws, timeout)
            report.cases += 1
            report.codes[outcome.code] += 1
            report.interrupted += outcome.interrupted
            if outcome.problem is not None:
                report.problems.append(outcome)
    return report


def _main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--timeout", type=float, default=20.0)
    args = parser.parse_args()
    report = fuzz(args.seed, args.cases, args.timeout)
    print(f"{report.cases} cases, exit codes {dict(report.codes)}, {report.interrupted} ended "
          f"by Ctrl+C at the {args.timeout:g}-s timeout, {len(report.problems)} problems")
    for kind, number in report.kinds().most_common():
        example = next(o for o in report.problems if o.kind == kind)
        print(f"  {number:5d}  {kind}   e.g. tdid {' '.join(map(repr, example.argv))}")
    return 1 if report.problems else 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    sys.exit(_main())
