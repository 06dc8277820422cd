"""The console: startup time to the first screen, and the run screen's frame rate at 50 Hz.

Issue 5 targets: first screen within 1.5 s; with the simulated PT326 at 50 Hz and the run screen
open, at least 10 plot frames per second and 100 % of the samples recorded in the session.

The console runs headless (Textual's test driver) in real time (``MonotonicClock``), so the
figures include the thread worker, the message traffic and the plotext rendering, but not the
terminal's own drawing. The frame rate counts the frames drawn from the run's first sample to
its end. Also shown: the full (generation-2) garbage collections during the run and the longest
(each holds the GIL, stopping the sampling thread and the screen), and how late the samples were
taken by the runner's own measure.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

STARTUP_SCRIPT = """
import time
start = time.perf_counter()
import asyncio
from pathlib import Path
import tempfile
from tdid_tui.app import TdidApp, make_app
from tdid_tui.config import ConsoleSettings
imported = time.perf_counter()

# The first frame of the settings screen: the moment Textual hands the composed screen to the
# driver to write to the terminal (headless here, so nothing is written).
frames = []
display = TdidApp._display
def first_frame(self, screen, renderable):
    if renderable is not None and not frames and type(screen).__name__ == "SetupScreen":
        frames.append(time.perf_counter())
    return display(self, screen, renderable)
TdidApp._display = first_frame

async def first_screen():
    folder = Path(tempfile.mkdtemp())
    app = make_app("pt326", folder / "s.tdid", settings=ConsoleSettings(),
                   settings_path=folder / "c.json")
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        idle = time.perf_counter()
        assert type(app.screen).__name__ == "SetupScreen"
    app.shutdown()
    return idle

idle = asyncio.run(first_screen())
print(f"{imported - start:.4f} {frames[0] - start:.4f} {idle - start:.4f}")
"""


def startup(repeats: int) -> None:
    """Wall time of a fresh ``python`` process until the settings screen's first frame.

    Also reported: when the console is first idle. The planner watches the plant at rest for
    two seconds in a thread from the first frame on (its noise and drift fill the form), and
    the test driver's idle wait includes part of that watch; the operator sees the form at
    the first frame.
    """
    totals, imports, frames, idles = [], [], [], []
    for _ in range(repeats):
        begin = time.perf_counter()
        output = subprocess.run(
            [sys.executable, "-c", STARTUP_SCRIPT], capture_output=True, text=True, check=True
        ).stdout.split()
        totals.append(time.perf_counter() - begin)
        imports.append(float(output[0]))
        frames.append(float(output[1]))
        idles.append(float(output[2]))
    print(
        f"Startup (median of {repeats}): imports {np.median(imports):.3f} s, first frame of the"
        f" settings screen {np.median(frames):.3f} s after interpreter start (target < 1.5 s);"
        f" first idle {np.median(idles):.3f} s (the watch at rest runs from the first frame);"
        f" whole process incl. exit {np.median(totals):.3f} s"
    )


async def frame_rate(duration: float) -> None:
    """Plot frames per second and samples recorded during a real-time 50 Hz run."""
    from engine.plant import MonotonicClock
    from sessions import Session
    from tdid_tui.app import make_app
    from tdid_tui.config import ConsoleSettings
    from tdid_tui.core.outcome import RunPlan
    from tdid_tui.core.samples import SampleBuffer
    from tdid_tui.screens.results import ResultsScreen
    from tdid_tui.screens.run import RunScreen
    from tdid_tui.widgets.signal_plot import SignalPlot

    frames: list[float] = []
    # full (generation-2) collections and how long each held the GIL: the pauses that cost
    # frames before the run froze the console's heap (tdid_tui.core.heap)
    collections: list[tuple[float, float]] = []
    collection_start = [0.0]

    def on_collection(phase: str, info: dict[str, int]) -> None:
        if info["generation"] != 2:
            return
        if phase == "start":
            collection_start[0] = time.perf_counter()
        else:
            collections.append((collection_start[0], time.perf_counter() - collection_start[0]))

    gc.callbacks.append(on_collection)
    first_sample = [math.inf]
    original_append = SampleBuffer.append

    def noting_append(self: SampleBuffer, t: float, r: float, u: float, y: float) -> None:
        first_sample[0] = min(first_sample[0], time.perf_counter())
        original_append(self, t, r, u, y)

    SampleBuffer.append = noting_append  # type: ignore[method-assign]
    original_render = SignalPlot.render

    def counting_render(self: SignalPlot) -> object:
        if self.id == "run-plot-y":
            frames.append(time.perf_counter())
        return original_render(self)

    SignalPlot.render = counting_render  # type: ignore[method-assign,assignment]
    folder = Path(tempfile.mkdtemp())
    session_path = folder / "bench.tdid"
    app = make_app(
        "pt326:seed=1",
        session_path,
        clock=MonotonicClock(),
        settings=ConsoleSettings(),
        settings_path=folder / "c.json",
    )
    plan = RunPlan("two-point", "step:amplitude=1,start=1", duration, 0.02)
    try:
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.pause()
            app.start_run(plan)
            await pilot.pause()
            screen = app.screen
            assert isinstance(screen, RunScreen)
            await asyncio.to_thread(screen.finished.wait, duration + 30.0)
            run_end = time.perf_counter()
            await app.workers.wait_for_complete()
            await pilot.pause()
            # how late the samples were taken (the runner's own measure, real-time runs)
            outcomes = [s.outcome for s in app.screen_stack if isinstance(s, ResultsScreen)]
            lateness = outcomes[-1].run.lateness if outcomes else np.zeros(0)
    finally:
        SignalPlot.render = original_render  # type: ignore[method-assign]
        gc.callbacks.remove(on_collection)
        SampleBuffer.append = original_append  # type: ignore[method-assign]
        app.shutdown()
    with Session.open(session_path) as session:
        (record,) = session.experiments()
        recorded = record.samples
    # the plots are drawn at mount, before the run's first sample: the rate is that of the
    # frames drawn from the first sample to the run's end
    during = [f for f in frames if first_sample[0] <= f <= run_end]
    span = during[-1] - during[0] if len(during) > 1 else float("nan")
    fps = (len(during) - 1) / span if span > 0 else float("nan")
    pauses = [pause for start, pause in collections if during and during[0] < start <= run_end]
    longest = f"{1e3 * max(pauses):.0f} ms" if pauses else "none"
    print(
        f"Run screen at 50 Hz for {duration:g} s: {fps:.1f} plot frames/s (target >= 10),"
        f" {recorded}/{plan.sample_count} samples recorded"
        f" ({100.0 * recorded / plan.sample_count:.1f} %, target 100 %);"
        f" {len(pauses)} full collections during the run, longest {longest};"
        f" samples late by at most {1e3 * float(np.max(lateness, initial=0.0)):.0f} ms"
        f" (median {1e3 * float(np.median(lateness)) if lateness.size else 0.0:.1f} ms)"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="10 s run, 3 startups")
    args = parser.parse_args(argv)
    startup(3 if args.quick else 5)
    asyncio.run(frame_rate(10.0 if args.quick else 30.0))


if __name__ == "__main__":
    main()
