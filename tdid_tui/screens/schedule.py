"""The gain schedule: local FOPDT models at several operating points, as Kealy (2003, §2.4,
Tables 2.3–2.5) identifies the pH rig, since one linear model cannot describe a titration
curve. Each level's step is planned for its local gain (issue 11:
:class:`tdid_tui.core.schedule.ScheduleService`), shown with its check before anything starts;
levels run one at a time with a live trend of u and y (Esc stops), and every point goes to the
session as it happens.
"""

from __future__ import annotations

import math
import threading
from typing import ClassVar

from rich.markup import escape
from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.widgets import (
    Checkbox,
    DataTable,
    Footer,
    Header,
    Input,
    Label,
    ProgressBar,
    Select,
    Static,
)
from textual.worker import Worker, WorkerState

from engine.controller import PIDSettings
from engine.gain_schedule import GainSchedule, ScheduleEntry
from engine.plant import Clock, Plant
from engine.tuning.presentation import ControllerUnits, written_settings
from tdid_tui.core.confirmation import schedule_lines
from tdid_tui.core.forms import methods_for_kind
from tdid_tui.core.heap import LIVE_RUN_HEAP, HeapHold
from tdid_tui.core.outcome import failure_text
from tdid_tui.core.preferences import Preferences
from tdid_tui.core.running import RunService
from tdid_tui.core.samples import SampleBuffer
from tdid_tui.core.schedule import (
    PointPlan,
    ScheduleForm,
    SchedulePlanning,
    ScheduleRecording,
    ScheduleRequest,
    ScheduleRun,
    ScheduleService,
    default_values,
    point_tuning,
    read_schedule_form,
)
from tdid_tui.screens.base import DrivingScreen
from tdid_tui.screens.confirm import ask_before_driving
from tdid_tui.widgets.signal_plot import Series, SignalPlot
from tdid_tui.widgets.suggestion_table import format_number, tuning_headers
from tdid_tui.widgets.toggles import TickBox

#: The form's fields: key -> label (with the unit template filled from the plant).
FIELDS: dict[str, str] = {
    "levels": "Operating levels u [{input}]",
    "step": "Steps [{input}] (auto: planned)",
    "settle": "Settle at each level [s]",
    "record": "Record after the step [s]",
}

#: Table columns, like Kealy (2003) Tables 2.3–2.5 plus the fit and the warnings.
COLUMNS: tuple[str, ...] = (
    "u",
    "step",
    "y",
    "K",
    "τ s",
    "d s",
    "d/τ",
    "fit %",
    "Kc",
    "Ti s",
    "warnings",
)
#: The plan's columns: each point's level, step, where the step came from, the local gain the
#: planner used and its check.
PLAN_COLUMNS: tuple[str, ...] = ("u", "step", "from", "K local", "check")


def entry_row(entry: ScheduleEntry, units: ControllerUnits | None = None) -> tuple[str, ...]:
    """One identified operating point as table cells, its PI in the operator's form."""
    warnings = "; ".join(entry.warnings) if entry.warnings else "–"
    tuning = point_tuning(entry)
    gain_text = integral_text = "–"
    if tuning is not None and tuning.get("Ti") is not None:
        written = written_settings(
            PIDSettings(Kc=float(tuning["Kc"]), Ti=float(tuning["Ti"])),
            ControllerUnits() if units is None else units,
        )
        gain_text = format_number(written[0].value, 3)
        integral_text = format_number(written[1].value, 3)
    elif tuning is not None:
        gain_text = format_number(tuning["Kc"], 3)
    return (
        format_number(entry.input_level),
        format_number(entry.step, 3),
        format_number(entry.output_level),
        format_number(entry.K),
        format_number(entry.tau),
        format_number(entry.d),
        format_number(entry.ratio, 3),
        f"{entry.fit_percent:.1f}",
        gain_text,
        integral_text,
        warnings,
    )


def failure_row(level: float, step: float, reason: str) -> tuple[str, ...]:
    """An operating point where the method failed, as table cells."""
    blanks = ("–",) * (len(COLUMNS) - 3)
    return (format_number(level), format_number(step, 3), *blanks, reason)


def gain_summary(schedule: GainSchedule) -> str:
    """One line about how much the local models differ (the reason for a schedule)."""
    if not schedule.entries:
        return "No operating point gave a model."
    gains = [abs(entry.K) for entry in schedule.entries]
    ratios = [entry.ratio for entry in schedule.entries]
    spread = max(gains) / min(gains) if min(gains) > 0.0 else math.inf
    return (
        f"|K| from {format_number(min(gains), 3)} to {format_number(max(gains), 3)}"
        f" (×{format_number(spread, 3)}), d/τ from {format_number(min(ratios), 3)} to"
        f" {format_number(max(ratios), 3)}"
    )


def plan_row(point: PointPlan) -> tuple[str, ...]:
    """One point of the plan as table cells: level, step, planned or yours, local gain, check."""
    mark = "✓" if point.ready else ("✗" if point.blocks else "⚠")
    return (
        format_number(point.level),
        format_number(point.step, 3),
        "planned" if point.source == "planned" else "yours",
        format_number(point.check.local_gain, 3),
        f"{mark} {point.verdict}",
    )


class ScheduleScreen(DrivingScreen[GainSchedule | None]):
    """Plan each level's step, identify local models over the operating range and show the
    gain-schedule table, with a live trend while it runs.

    Args:
        runs: the console's plant, clock and session (every level is recorded).
        preferences: the operator's controller units for the tuning columns.
        plant: another plant to run on (None: the console's); opened and closed at every level.
        clock: the runs' clock (None: the console's).
    """

    SUB_TITLE = "Gain schedule"

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("ctrl+r", "start", "Start", priority=True),
        Binding("escape", "back", "Stop/Back"),
        Binding("f1", "app.help", "Help"),
    ]

    class PointDone(Message):
        """One operating point finished (in the worker's thread; handled on the UI's)."""

        def __init__(self, done: int, schedule: GainSchedule) -> None:
            super().__init__()
            self.done = done
            self.schedule = schedule

    def __init__(
        self,
        runs: RunService,
        preferences: Preferences,
        *,
        plant: Plant | None = None,
        clock: Clock | None = None,
    ) -> None:
        super().__init__()
        self.runs = runs
        self.preferences = preferences
        self.service = ScheduleService(runs, plant, clock)
        # Set whenever no worker drives the plant (before the first start, and once a
        # schedule's worker returned with the plant at its safe input): quitting waits on it.
        self.finished.set()
        #: The heap frozen while a schedule samples its plant (see tdid_tui.core.heap).
        self._heap_hold = HeapHold()
        self.schedule: GainSchedule | None = None
        self.errors: dict[str, str] = {}
        #: The form as last read.
        self.form: ScheduleForm | None = None
        #: The plan of :attr:`form` once made (None: being made, or the form has errors).
        self.planning: SchedulePlanning | None = None
        #: Why the last plan could not be made (the planner refused, the watch failed).
        self.plan_error: str | None = None
        #: The request running or last run.
        self.request: ScheduleRequest | None = None
        self.running = False
        self._rows: list[tuple[str, tuple[str, ...]]] = []
        self._worker: Worker[ScheduleRun] | None = None
        self._plan_worker: Worker[tuple[ScheduleForm, SchedulePlanning]] | None = None
        #: Plans asked for so far (the newest one's number).
        self._plan_generation = 0
        #: Operating points identified so far in the current run.
        self.done = 0
        #: The last schedule (complete or stopped), returned when the screen is left.
        self.dismiss_value: GainSchedule | None = None
        #: The live trend: every sample of the schedule on its own time axis.
        self.trend = SampleBuffer()
        #: The point whose run the trend shows now (index into the request's points).
        self.trend_point = 0
        self._plotted = -1
        #: What the lower half shows: ``plan`` (each point's step and check) or ``run``.
        self.view = "plan"

    @property
    def plant(self) -> Plant:
        """The plant the schedule runs on."""
        return self.service.plant

    @property
    def recording(self) -> ScheduleRecording | None:
        """The session record of the current or last schedule (None: not recorded)."""
        return self.service.recording

    # -- layout --------------------------------------------------------------------------------
    def compose(self) -> ComposeResult:
        info = self.plant.info
        defaults = default_values(info)
        methods = methods_for_kind("step")
        yield Header()
        yield Static(
            f"[b]{escape(info.name)}[/b]  input {info.input_min:g}–{info.input_max:g}"
            f" {escape(info.input_unit)}, output in {escape(info.output_unit)}, every"
            f" {info.nominal_sample_period:g} s",
            id="schedule-plant",
        )
        with Vertical(id="schedule-form"):
            for key, label in FIELDS.items():
                with Horizontal(classes="schedule-row"):
                    yield Label(
                        label.format(input=info.input_unit),
                        classes="schedule-label",
                        markup=False,
                    )
                    yield Input(value=defaults[key], id=f"field-{key}", classes="schedule-input")
                    yield Static("", id=f"error-{key}", classes="schedule-error")
            with Horizontal(classes="schedule-row"):
                yield Label("Method", classes="schedule-label")
                yield Select(
                    [(f"{info.id} ({info.model.upper()})", info.id) for info in methods],
                    value="two-point"
                    if any(info.id == "two-point" for info in methods)
                    else methods[0].id,
                    allow_blank=False,
                    compact=True,
                    id="schedule-method",
                )
                yield TickBox("Both directions", id="schedule-both", compact=True)
        with Horizontal(id="schedule-progress-row"):
            yield ProgressBar(total=1, show_eta=False, id="schedule-progress")
            yield Static("", id="schedule-status")
        yield DataTable(id="schedule-plan", cursor_type="row", zebra_stripes=True)
        yield DataTable(id="schedule-table", cursor_type="row", zebra_stripes=True)
        yield Static("", id="schedule-level")
        with Horizontal(id="schedule-trend"):
            yield SignalPlot("Output y", f"y ({info.output_unit})", id="schedule-plot-y")
            yield SignalPlot("Input u", f"u ({info.input_unit})", id="schedule-plot-u")
        yield Static("", id="schedule-detail")
        yield Footer()

    def on_mount(self) -> None:
        self.query_one("#schedule-plan", DataTable).add_columns(*PLAN_COLUMNS)
        table = self.query_one("#schedule-table", DataTable)
        table.add_columns(*COLUMNS[:-3], *tuning_headers(self.units), COLUMNS[-1])
        self._show_view("plan")
        rate = max(1.0, min(self.preferences.settings.plot_rate, 30.0))
        self.set_interval(1.0 / rate, self.refresh_trend)
        self._check()
        self.query_one("#field-levels", Input).focus()

    def _show_view(self, view: str) -> None:
        """What the screen shows below the progress line.

        ``plan``: the form and each point's step with its check; ``run``: the table and the
        live trend, the form hidden (nothing in it can change while the schedule runs, and at
        80×24 the trend needs its rows); ``done``: the form and the table.
        """
        self.view = view
        self.query_one("#schedule-form").display = view != "run"
        self.query_one("#schedule-plan", DataTable).display = view == "plan"
        self.query_one("#schedule-table", DataTable).display = view != "plan"
        for selector in ("#schedule-level", "#schedule-trend"):
            self.query_one(selector).display = view == "run"

    @property
    def units(self) -> ControllerUnits:
        """The operator's controller (F7 settings) for this plant; engineering units when the
        screen runs outside the console."""
        return self.preferences.controller_units(self.plant.info)

    # -- the form and its plan -----------------------------------------------------------------
    @property
    def method(self) -> str:
        value = self.query_one("#schedule-method", Select).value
        return str(value) if isinstance(value, str) else "two-point"

    def _read(self) -> ScheduleForm:
        values = {key: self.query_one(f"#field-{key}", Input).value for key in FIELDS}
        return read_schedule_form(
            values,
            self.plant.info,
            method=self.method,
            both_directions=self.query_one("#schedule-both", Checkbox).value,
        )

    def _check(self) -> ScheduleForm:
        """Read the form, mark its errors and plan it anew when it changed."""
        form = self._read()
        self.errors = form.errors
        for key in FIELDS:
            message = form.errors.get(key, "")
            self.query_one(f"#error-{key}", Static).update(
                f"✗ {escape(message)}" if message else ""
            )
            self.query_one(f"#field-{key}", Input).set_class(bool(message), "-invalid")
        if form != self.form:
            self.form = form
            self.planning = None
            self.plan_error = None
            if not self.running:
                self._show_view("plan")
            self._show_plan()
            if form.valid:
                self._start_planning(form)
        if not self.running:
            self._show_status()
        return form

    def _start_planning(self, form: ScheduleForm) -> None:
        if self.service.needs_watch:
            # The watch holds the plant's operating input: quitting waits for it.
            self.finished.clear()
        self._plan_generation += 1
        self._plan_worker = self.plan_schedule(form, self.cancel, self._plan_generation)

    @work(thread=True, exclusive=True, exit_on_error=False, group="schedule-plan")
    def plan_schedule(
        self, form: ScheduleForm, cancel: threading.Event, generation: int
    ) -> tuple[ScheduleForm, SchedulePlanning]:
        """Each point's step (in a thread): the plant watched at rest first when it has not
        been, then the planner (a few hundred ms on five levels)."""
        try:
            return form, self.service.plan(form, cancel)
        finally:
            # The newest plan ends last (it waits for any watch before it): only then is the
            # plant free again, unless a schedule started meanwhile.
            if generation == self._plan_generation and not self.running:
                self.finished.set()

    def _show_plan(self) -> None:
        table = self.query_one("#schedule-plan", DataTable)
        table.clear()
        if self.planning is not None:
            for point in self.planning.points:
                table.add_row(*plan_row(point))
        self._show_detail(table.cursor_row)

    def _show_status(self) -> None:
        status = self.query_one("#schedule-status", Static)
        request = self.request
        form = self.form
        if self.running and request is not None:
            points = len(request.points)
            status.update(
                f"Identifying: {self.done}/{points} operating points done."
                + (" Stopping after this level…" if self.cancel.is_set() else " Esc stops.")
            )
        elif form is None or not form.valid:
            status.update("[b]✗[/b] Fix the fields marked ✗ to start.")
        elif self.schedule is not None and self.view == "done" and request is not None:
            schedule = self.schedule
            failed = f", {len(schedule.failures)} failed" if schedule.failures else ""
            points = len(schedule.entries) + len(schedule.failures)
            total = len(request.points)
            ended = "Done" if points == total else f"Stopped after {points}/{total}"
            recording = self.recording
            saved = (
                ""
                if recording is None
                else f" Saved as schedule {recording.schedule_id} of the session."
            )
            status.update(
                f"{ended}: {len(schedule.entries)} model(s){failed} by {schedule.method}."
                f" {gain_summary(schedule)}.{saved} Ctrl+R runs again."
            )
        elif self.plan_error is not None:
            status.update(f"[b]✗[/b] No plan: {escape(self.plan_error)}")
        elif self.planning is None:
            watching = (
                "Watching the plant at rest, then planning"
                if self.service.needs_watch
                else "Planning"
            )
            status.update(f"{watching} each level's step… (nothing can start until it is done)")
        elif self.planning.refusal is not None:
            status.update(
                f"[b]✗ Not ready[/b]: {escape(self.planning.refusal)}. Change the level or type"
                " a step for it."
            )
        else:
            points = len(self.planning.points)
            per_level = form.settle + form.record
            warned = len(self.planning.warnings)
            caution = f" {warned} of your steps warn (⚠)." if warned else ""
            status.update(
                f"Ready: {points} operating point(s), {per_level:g} s each"
                f" ({points * per_level:g} s).{caution} Enter or Ctrl+R starts."
            )

    @on(Input.Changed)
    @on(Checkbox.Changed)
    @on(Select.Changed)
    def _field_changed(self, event: Message) -> None:
        event.stop()
        self._check()

    @on(Input.Submitted)
    def _field_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self.action_start()

    # -- running -------------------------------------------------------------------------------
    def _refusal(self, form: ScheduleForm) -> str | None:
        """Why nothing can start now, or None."""
        if not form.valid:
            return next(iter(form.errors.values()))
        if self.plan_error is not None:
            return f"no plan: {self.plan_error}"
        planning = self.planning
        if planning is None or planning.form != form:
            return "each level's step is still being planned; wait for the plan"
        return planning.refusal

    def action_start(self) -> None:
        """Enter / Ctrl+R: start the schedule when every level is ready and nothing runs."""
        if self.running:
            return
        form = self._check()
        refusal = self._refusal(form)
        if refusal is not None:
            if not form.valid:
                self.query_one(f"#field-{next(iter(form.errors))}", Input).focus()
            self.notify(refusal, title="Cannot start", severity="error", timeout=6)
            return
        planning = self.planning
        assert planning is not None
        request = planning.request()
        lines = schedule_lines(
            self.plant.info,
            request.levels,
            request.points,
            request.settle,
            request.record,
            len(request.points),
        )
        lines += [f"⚠ {warning}" for warning in planning.warnings]
        ask_before_driving(
            self, self.plant.info, "Start the gain schedule", lines, lambda: self._start(request)
        )

    def _start(self, request: ScheduleRequest) -> None:
        """Start the schedule the operator agreed to (the form is not read again)."""
        if self.running:
            return
        self.cancel = threading.Event()
        self.schedule = None
        self.request = request
        self._rows = []
        self.done = 0
        self.running = True
        self.finished.clear()
        self.trend = SampleBuffer()
        self.trend_point = 0
        self._plotted = -1
        self._show_view("run")
        self.query_one("#schedule-table", DataTable).clear()
        self.query_one("#schedule-detail", Static).update("")
        self.query_one("#schedule-progress", ProgressBar).update(
            total=len(request.points), progress=0
        )
        self._show_status()
        self._heap_hold = LIVE_RUN_HEAP.hold()
        self._worker = self.run_schedule(request, self.cancel)

    @work(thread=True, exclusive=True, exit_on_error=False, group="schedule")
    def run_schedule(self, request: ScheduleRequest, cancel: threading.Event) -> ScheduleRun:
        """Identify every operating point in turn (in a thread); posts one PointDone per point
        and feeds the trend. A device that fails ends the schedule (raised here, after its
        points were recorded, so the one failure path below shows it)."""
        trend = self.trend

        def on_sample(index: int, t: float, r: float, u: float, y: float) -> None:
            self.trend_point = index
            trend.append(t, r, u, y)

        def on_point(schedule: GainSchedule, done: int) -> None:
            self.post_message(self.PointDone(done, schedule))

        try:
            run = self.service.run(request, cancel, on_point=on_point, on_sample=on_sample)
        finally:
            self.finished.set()
            self._heap_hold.release()
        if run.error is not None:
            raise run.error
        return run

    def refresh_trend(self) -> None:
        """Redraw the live trend and the current level's readout when samples arrived (timer)."""
        request = self.request
        count = len(self.trend)
        if request is None or count == self._plotted:
            return
        self._plotted = count
        t, _, u, y = self.trend.snapshot()
        self.query_one("#schedule-plot-y", SignalPlot).show([Series("y", t, y)])
        self.query_one("#schedule-plot-u", SignalPlot).show([Series("u", t, u)])
        latest = self.trend.latest()
        index = min(self.trend_point, len(request.points) - 1)
        level, step = request.points[index]
        info = self.plant.info
        reading = (
            ""
            if latest is None
            else f"   t {latest[0]:.1f} s   u {latest[2]:.4g} {info.input_unit}"
            f"   y {latest[3]:.4g} {info.output_unit}"
        )
        self.query_one("#schedule-level", Static).update(
            f"Level [b]{index + 1}/{len(request.points)}[/b]: u {level:g} {info.input_unit},"
            f" step {step:+.3g}{reading}"
        )

    def on_schedule_screen_point_done(self, message: ScheduleScreen.PointDone) -> None:
        self.done = message.done
        self.query_one("#schedule-progress", ProgressBar).update(progress=message.done)
        self._show_table(message.schedule)
        if self.running:
            self._show_status()

    def _show_table(
        self, schedule: GainSchedule, stopped: tuple[float, float, str] | None = None
    ) -> None:
        rows = [("entry", entry_row(entry, self.units)) for entry in schedule.entries]
        rows += [("failure", failure_row(*failure)) for failure in schedule.failures]
        if stopped is not None:
            rows.append(("stopped", failure_row(*stopped)))
        # Sorted by operating level, as the thesis's tables are.
        rows.sort(key=lambda row: (float(row[1][0]), float(row[1][1])))
        if rows == self._rows:
            return
        self._rows = rows
        table = self.query_one("#schedule-table", DataTable)
        table.clear()
        for _, cells in rows:
            table.add_row(*cells)
        self._show_detail(table.cursor_row)

    @on(DataTable.RowHighlighted)
    def _row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        event.stop()
        if (event.data_table.id == "schedule-plan") == (self.view == "plan"):
            self._show_detail(event.cursor_row)  # the table shown, not the hidden one

    def _show_detail(self, index: int) -> None:
        detail = self.query_one("#schedule-detail", Static)
        if self.view == "plan":
            points = self.planning.points if self.planning is not None else ()
            if not 0 <= index < len(points):
                detail.update("")
                return
            point = points[index]
            why = [*point.check.problems] if not point.ready else [*point.check.reasoning]
            detail.update(
                f"[b]u = {point.level:g}[/b], step {point.step:+.3g}: "
                + escape("; ".join(why) or point.verdict)
            )
            return
        if not 0 <= index < len(self._rows):
            detail.update("")
            return
        kind, cells = self._rows[index]
        if kind == "failure":
            detail.update(f"[b]u = {cells[0]}[/b]: the method failed: {escape(cells[-1])}")
        elif kind == "stopped":
            detail.update(f"[b]u = {cells[0]}[/b]: {escape(cells[-1])}")
        else:
            detail.update(f"[b]u = {cells[0]}[/b], step {cells[1]}: {escape(cells[-1])}")

    def on_worker_state_changed(self, event: Worker.StateChanged) -> None:
        """The one place the plan's and the schedule's ends and failures are handled."""
        if event.worker is self._plan_worker:
            self._plan_state_changed(event)
            return
        if event.worker is not self._worker:
            return
        if event.state == WorkerState.SUCCESS:
            run = event.worker.result
            assert isinstance(run, ScheduleRun)
            self.running = False
            self.schedule = run.schedule
            self._show_view("done")
            self._show_table(run.schedule, run.stopped_at)
            self._show_status()
            self.dismiss_value = run.schedule
        elif event.state == WorkerState.CANCELLED:
            # Cancelled before its thread ran (the screen left at once): nothing drives the plant.
            self.running = False
            self.finished.set()
            self._heap_hold.release()
        elif event.state == WorkerState.ERROR:
            self.running = False
            error = event.worker.error
            self._show_view("done")
            self.query_one("#schedule-status", Static).update(
                f"[b]{escape(failure_text('Gain schedule', error))}[/b]"
            )
            self.notify(str(error), title="Gain schedule", severity="error", timeout=8)

    def _plan_state_changed(self, event: Worker.StateChanged) -> None:
        if event.state == WorkerState.SUCCESS:
            result = event.worker.result
            assert isinstance(result, tuple)
            form, planning = result
            if form != self.form:
                return  # made for a form since changed: its successor is being made
            self.planning = planning
        elif event.state == WorkerState.ERROR:
            self.plan_error = str(event.worker.error)
        else:
            return
        self._show_plan()
        if not self.running:
            self._show_status()

    def action_back(self) -> None:
        """Esc: stop after the current level while running, else go back with the schedule."""
        if self.running:
            self.cancel.set()
            self._show_status()
            return
        self.dismiss(self.dismiss_value)

    def on_unmount(self) -> None:
        self.cancel.set()
        self._heap_hold.release()
