"""The live run: plots of y and u, readouts, progress; Esc aborts.

The session recorder is the runner's sink, so every sample is recorded whatever the screen
does; the plots are redrawn from a sample buffer on a timer, so a fast plant never floods it.
"""

from __future__ import annotations

import math
from typing import ClassVar

from rich.markup import escape
from textual import work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.message import Message
from textual.reactive import reactive
from textual.widgets import Footer, Header, ProgressBar, Static
from textual.worker import Worker, WorkerState

from engine.errors import TdidValueError
from tdid_tui.config import SPEED_CHOICES, speed_factor, speed_label
from tdid_tui.core.heap import LIVE_RUN_HEAP, HeapHold
from tdid_tui.core.outcome import RunOutcome, RunPlan, failure_state, failure_text
from tdid_tui.core.preferences import Preferences
from tdid_tui.core.running import RunService, sweep_position
from tdid_tui.core.samples import SampleBuffer
from tdid_tui.messages import NewRunRequested, RunFinished
from tdid_tui.screens.base import DrivingScreen
from tdid_tui.widgets.signal_plot import Series, SignalPlot


class RunScreen(DrivingScreen[None]):
    """Runs one plan on the plant and shows it live."""

    SUB_TITLE = "Run"

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("escape", "abort", "Abort run", priority=True),
        Binding("plus,equals_sign", "faster", "Faster"),
        Binding("minus", "slower", "Slower"),
        Binding("f1", "app.help", "Help"),
    ]

    class SampleTaken(Message):
        """The latest sample of the run (coalesced: only the newest pending one is delivered)."""

        def __init__(self, t: float, r: float, u: float, y: float) -> None:
            super().__init__()
            self.t, self.r, self.u, self.y = t, r, u, y

        def can_replace(self, message: Message) -> bool:
            return isinstance(message, RunScreen.SampleTaken)

    samples_taken: reactive[int] = reactive(0, init=False)
    """Samples taken so far; clamped to the plan's count, shown by the progress bar."""

    state: reactive[str] = reactive("running")
    """``running``, ``aborting``, ``finished`` or ``failed``."""

    def __init__(self, plan: RunPlan, runs: RunService, preferences: Preferences) -> None:
        super().__init__()
        self.plan = plan
        self.runs = runs
        self.preferences = preferences
        self.buffer = SampleBuffer()
        self._plotted = -1
        self._latest: tuple[float, float, float, float] | None = None
        self._worker: Worker[RunOutcome] | None = None
        self._heap_hold = HeapHold()

    def compose(self) -> ComposeResult:
        info = self.runs.info
        yield Header()
        yield Static(self._status_text(), id="run-status")
        yield Static(self._readout_text(), id="run-readouts")
        yield Static(self._speed_text(), id="run-speed")
        yield ProgressBar(total=self.plan.sample_count, show_eta=False, id="run-progress")
        yield SignalPlot("Output y", f"y ({info.output_unit})", id="run-plot-y")
        yield SignalPlot("Input u", f"u ({info.input_unit})", id="run-plot-u")
        yield Footer()

    def on_mount(self) -> None:
        self._show_speed()
        rate = max(1.0, min(self.preferences.settings.plot_rate, 30.0))
        self.set_interval(1.0 / rate, self.refresh_plots)
        # While the plant is sampled, full collections walk only what the run allocates (their
        # pauses stop the sampling thread and the plots alike); released when sampling ends.
        self._heap_hold = LIVE_RUN_HEAP.hold()
        self._worker = self.run_plan()

    @work(thread=True, exclusive=True, exit_on_error=False, group="experiment")
    def run_plan(self) -> RunOutcome:
        """The experiment loop (in a thread): run, record, identify, suggest."""

        def on_sample(t: float, r: float, u: float, y: float) -> None:
            self.buffer.append(t, r, u, y)
            self.post_message(self.SampleTaken(t, r, u, y))

        def on_run_end() -> None:
            self.finished.set()
            self._heap_hold.release()

        try:
            return self.runs.run(self.plan, self.cancel, on_sample, on_run_end=on_run_end)
        finally:
            self.finished.set()
            self._heap_hold.release()

    def on_unmount(self) -> None:
        # However the console ends (Ctrl+Q, an exit from the command palette, a signal), a run
        # still going is aborted, so the runner writes the safe input (and says what it confirmed).
        self.cancel.set()
        self._heap_hold.release()

    # -- live view -----------------------------------------------------------------------------
    def on_run_screen_sample_taken(self, message: RunScreen.SampleTaken) -> None:
        # The buffer, not the message, is the truth: coalesced messages may lag behind it.
        self._show_latest()

    def _show_latest(self) -> None:
        self._latest = self.buffer.latest()
        count = len(self.buffer)
        if count == self.samples_taken:
            self.query_one("#run-readouts", Static).update(self._readout_text())
        self.samples_taken = count

    def _show_speed(self) -> None:
        line = self.query_one("#run-speed", Static)
        text = self._speed_text()
        line.update(text)
        line.display = bool(text)

    def _speed_text(self) -> str:
        """The speed of a simulated plant and the frequency a sweep applies ("" for neither)."""
        parts = []
        if self.runs.speed_applies:
            parts.append(
                f"Speed [b]{speed_label(self.runs.speed)}[/b] real time (simulated plant;"
                " + faster, − slower)"
            )
        t = self._latest[0] if self._latest is not None else 0.0
        position = sweep_position(self.plan.experiment, t)
        if position is not None:
            phase = "settling" if position.settling else "analysed"
            parts.append(
                f"sweep ω {position.omega:g} rad/s ({position.index} of {position.count}, {phase})"
            )
        return "   ".join(parts)

    def _change_speed(self, step: int) -> None:
        """Next faster (``step`` 1) or slower (−1) speed factor of :data:`SPEED_CHOICES`."""
        factors = [speed_factor(choice) for choice in SPEED_CHOICES]
        current = self.runs.speed
        index = min(range(len(factors)), key=lambda i: abs(factors[i] - current))
        if math.isinf(current):
            index = len(factors) - 1
        factor = factors[max(0, min(index + step, len(factors) - 1))]
        try:
            self.runs.set_speed(factor)
        except TdidValueError as error:  # a real plant (the keys are not offered there)
            self.notify(str(error), severity="warning")
            return
        self._show_speed()

    def action_faster(self) -> None:
        """+: a simulated plant runs faster (1×, 2×, 5×, 10×, 50×, max)."""
        self._change_speed(1)

    def action_slower(self) -> None:
        """−: a simulated plant runs slower, down to real time."""
        self._change_speed(-1)

    def validate_samples_taken(self, count: int) -> int:
        return max(0, min(count, self.plan.sample_count))

    def watch_samples_taken(self, count: int) -> None:
        self.query_one("#run-progress", ProgressBar).update(progress=count)
        self.query_one("#run-readouts", Static).update(self._readout_text())
        if sweep_position(self.plan.experiment, 0.0) is not None:
            self._show_speed()  # the sweep's frequency moves on

    def watch_state(self, state: str) -> None:
        if self.is_mounted:
            self.query_one("#run-status", Static).update(self._status_text())
            self.refresh_bindings()

    def _status_text(self) -> str:
        spec = self.plan.experiment_spec
        texts = {
            "running": f"Running [b]{spec}[/b], {self.plan.duration:g} s. Esc aborts.",
            "aborting": (
                f"Aborting [b]{spec}[/b]: writing the safe input"
                f" {self.runs.info.safe_input:g} {self.runs.info.input_unit}…"
            ),
            "finished": f"Finished [b]{spec}[/b]; identifying…",
            "failed": "",
        }
        return texts.get(self.state, "")

    def _readout_text(self) -> str:
        info = self.runs.info
        if self._latest is None:
            return (
                f"t 0 / {self.plan.duration:g} s   waiting for the first sample"
                f" (every {self.plan.sample_period:g} s)"
            )
        t, r, u, y = self._latest
        remaining = max(0.0, self.plan.duration - t)
        setpoint = f"   r {r:.3f} {info.output_unit}" if math.isfinite(r) else ""
        return (
            f"t {t:.2f} / {self.plan.duration:g} s   remaining {remaining:.1f} s{setpoint}"
            f"   u {u:.3f} {info.input_unit}   y {y:.3f} {info.output_unit}"
        )

    def refresh_plots(self) -> None:
        """Redraw the plots and readouts from the buffer when new samples arrived (timer,
        ~10 Hz)."""
        if self.state == "running":
            self._show_latest()
        count = len(self.buffer)
        if count == self._plotted:
            return
        self._plotted = count
        t, r, u, y = self.buffer.snapshot()
        series_y = [Series("y", t, y)]
        if r.size and bool(math.isfinite(float(r[-1]))):
            series_y.append(Series("r", t, r))
        self.query_one("#run-plot-y", SignalPlot).show(series_y)
        self.query_one("#run-plot-u", SignalPlot).show([Series("u", t, u)])

    # -- ending ----------------------------------------------------------------------------------
    def action_abort(self) -> None:
        """Esc: abort a run that goes on; after a failure, back to the settings."""
        if self.state == "running":
            self.cancel.set()
            self.state = "aborting"
        elif self.state == "failed":
            self.post_message(NewRunRequested())

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "abort":
            return self.state in ("running", "failed")
        if action in ("faster", "slower"):
            # Not offered on a real plant: its time is the wall clock.
            return self.runs.speed_applies and self.state == "running"
        return True

    def on_worker_state_changed(self, event: Worker.StateChanged) -> None:
        """The one place run failures are handled."""
        if event.worker is not self._worker:
            return
        if event.state == WorkerState.SUCCESS:
            outcome = event.worker.result
            assert isinstance(outcome, RunOutcome)
            self.state = "finished"
            self.refresh_plots()
            state = outcome.run.input_state
            if state is not None and not state.simulated and not outcome.run.completed:
                # The run ended early on a real plant: what was confirmed about its input.
                self.notify(
                    state.sentence(),
                    title="Plant",
                    severity="information" if state.known else "error",
                    timeout=12,
                )
            self.post_message(RunFinished(outcome))
        elif event.state == WorkerState.ERROR:
            error = event.worker.error
            self.state = "failed"
            # What is known about the plant, not what was meant (issue 14).
            self.query_one("#run-status", Static).update(
                f"[b]{escape(failure_text('Run', error))}[/b] Esc: back to the settings."
            )
            state = failure_state(error)
            self.notify(
                str(error) if state is None else state.sentence(),
                title="Run failed",
                severity="error",
                timeout=12,
            )
