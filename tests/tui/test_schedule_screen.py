"""Pilot tests of the gain-schedule screen (pH-rig workflow, Kealy 2003 §2.4): the default
schedule on the simulated pH rig with each level's step planned, the plan and the live trend on
screen, bad values in every field, stopping between levels, a level where the method fails, a
device that fails, the schedule recorded in the session file (runs, samples, models, the table)
and re-identified from it, and Ctrl+Q in the middle of a level. The form's reading and the
planning are tested below the screen (tests/unit/test_schedule_service.py).

Reference values: the pH rig's static titration curve ``PhRig.steady_state_ph`` (a charge
balance, drivers/ph.py) gives the chord gain ΔpH/Δu of each step exactly; after 30 s (about
fifteen time constants) the step has settled, and the two-point method reads the final value
from the last tenth of the record (60 samples of σ = 0.01 pH noise: ±0.0013 pH), so K is
within 0.002 pH/% plus 5 % of the chord gain (the fit of the rise does not change K).

Recording references: the stored step window is the method's input sample for sample, so the
model stored for a point and the model re-identified from the stored experiment must equal the
screen's entry exactly; sample counts follow from the runner's timing (sample k at k·h) and the
window cut :class:`engine.gain_schedule.LevelWindow`.
"""

from __future__ import annotations

import asyncio
import gc
import threading
from pathlib import Path

import pytest
from textual.pilot import Pilot
from textual.widgets import Checkbox, DataTable, Input, Static

from drivers.registry import plant_from_spec
from engine.gain_schedule import GainSchedule, LevelWindow, local_tuning, plan_gain_schedule
from engine.plant import SimulatedClock
from sessions import Session
from tdid_tui.app import TdidApp
from tdid_tui.core.heap import LIVE_RUN_HEAP
from tdid_tui.core.running import rest_samples
from tdid_tui.core.schedule import default_values, read_schedule_form
from tdid_tui.screens.browser import BrowserScreen
from tdid_tui.screens.results import ResultsScreen
from tdid_tui.screens.schedule import ScheduleScreen
from tdid_tui.widgets.signal_plot import SignalPlot
from tests.support.console import FailingPlant, GatedClock, build_app
from tests.support.pilot import settle

SIZE = (80, 24)
#: Longest the gated clock holds a run before failing the test instead of hanging, s.
GATE_TIMEOUT = 30.0


class HoldingClock(SimulatedClock):
    """A simulated clock that holds the run at its ``hold_at``-th wait until ``release`` is set,
    so a test can press Esc while a level is being identified (no sleeping, no timing)."""

    def __init__(self, hold_at: int) -> None:
        super().__init__()
        self.hold_at = hold_at
        self.calls = 0
        self.held = threading.Event()
        self.release = threading.Event()

    def sleep_until(self, deadline: float, cancel: threading.Event) -> None:
        self.calls += 1
        if self.calls == self.hold_at:
            self.held.set()
            if not self.release.wait(GATE_TIMEOUT):
                raise RuntimeError("the test never released the held run")
        super().sleep_until(deadline, cancel)


async def open_schedule(
    pilot: Pilot[int], clock: SimulatedClock | None = None
) -> tuple[ScheduleScreen, list[GainSchedule | None]]:
    results: list[GainSchedule | None] = []
    app = pilot.app
    assert isinstance(app, TdidApp)
    services = app.services
    screen = ScheduleScreen(services.runs, services.preferences, clock=clock or SimulatedClock())
    await pilot.pause()
    pilot.app.push_screen(screen, results.append)
    await settle(pilot)  # the plant watched at rest and each level's step planned
    return screen, results


async def start(pilot: Pilot[int]) -> None:
    """Ctrl+R once the plan of the form as typed is made (nothing starts before)."""
    await settle(pilot)
    await pilot.press("ctrl+r")


async def finish(pilot: Pilot[int]) -> None:
    await pilot.app.workers.wait_for_complete()
    await pilot.pause()
    await pilot.pause()


async def set_field(pilot: Pilot[int], screen: ScheduleScreen, key: str, text: str) -> None:
    """Clear a field and type ``text`` into it with the keyboard."""
    field = screen.query_one(f"#field-{key}", Input)
    field.focus()
    field.value = ""
    await pilot.press(*text)
    await pilot.pause()


def text_of(screen: ScheduleScreen, selector: str) -> str:
    return str(screen.query_one(selector, Static).render())


def table_rows(screen: ScheduleScreen) -> list[list[str]]:
    table = screen.query_one("#schedule-table", DataTable)
    return [[str(cell) for cell in table.get_row_at(index)] for index in range(table.row_count)]


def test_defaults_follow_the_plant() -> None:
    info = plant_from_spec("ph").info
    assert default_values(info) == {
        "levels": "20 35 50 65 80",
        "step": "auto",
        "settle": "30",
        "record": "30",
    }
    form = read_schedule_form(default_values(info), info)
    assert form.valid and form.points == 5 and form.steps == (None,) * 5
    # A plant without input limits gets levels around its operating input.
    unlimited = plant_from_spec("fopdt:K=1,tau=1,d=1").info
    assert default_values(unlimited)["levels"] == "-2 -1 0 1 2"


@pytest.mark.parametrize(
    ("field", "text", "fragment"),
    [
        ("levels", "", "at least one level"),
        ("levels", "20 abc", "'abc' is not a number"),
        ("levels", "120", "outside the limits"),
        ("levels", "nan", "not a number"),
        ("step", "x", "not a number"),
        ("step", "0", "non-zero"),
        ("step", "30", "outside the limits"),
        ("step", "1 2", "2 steps for 5 levels"),
        ("step", "auto 1 2 3 nope", "'nope' is not a number or 'auto'"),
        ("settle", "-1", "> 0 s"),
        ("settle", "", "not a number"),
        ("record", "0", "> 0 s"),
        ("record", "1e9", "samples per level"),
    ],
)
def test_check_reports_each_bad_field(field: str, text: str, fragment: str) -> None:
    info = plant_from_spec("ph").info
    values = {**default_values(info), field: text}
    form = read_schedule_form(values, info)
    assert not form.valid
    assert fragment in form.errors[field], form.errors


def test_both_directions_must_stay_inside_the_limits() -> None:
    info = plant_from_spec("ph").info
    values = {**default_values(info), "levels": "3", "step": "5"}
    assert read_schedule_form(values, info).valid
    form = read_schedule_form(values, info, both_directions=True)
    assert "outside the limits" in form.errors["step"]


async def test_ph_rig_schedule_is_planned_per_level_trended_and_matches_the_titration_curve(
    tmp_path: Path,
) -> None:
    """The default form on the pH rig: every level's step planned and shown with its check
    (the steps are the engine planner's for the noise the screen watched), the live trend
    mid-run with the level running, then the table against the titration curve."""
    # 30 s + 30 s at 0.05 s: 1201 samples a level, each after one wait of the clock; hold the
    # third level at its 700th wait, so 699 of its samples were taken.
    clock = HoldingClock(hold_at=2 * 1201 + 700)
    app, plant = build_app(tmp_path, plant_spec="ph:seed=1")
    async with app.run_test(size=SIZE) as pilot:
        screen, results = await open_schedule(pilot, clock)
        assert "Ready: 5 operating point(s)" in text_of(screen, "#schedule-status")
        observation = screen.service.observation
        assert observation is not None and observation.samples == rest_samples(0.05)
        planned = plan_gain_schedule(
            plant.info, (20, 35, 50, 65, 80), observation, settle=30.0, record=30.0
        )
        plan_rows = [
            [str(cell) for cell in row]
            for row in (
                screen.query_one("#schedule-plan", DataTable).get_row_at(index)
                for index in range(5)
            )
        ]
        assert [row[1] for row in plan_rows] == [f"{step:.3g}" for step in planned.steps]
        assert all(row[2] == "planned" and row[4] == "✓ ready" for row in plan_rows)
        # One step cannot suit the curve: at neutrality a hundredth of the step at 20 %.
        assert abs(planned.steps[2]) < 0.01 * abs(planned.steps[0])
        await pilot.press("enter")  # in the levels field
        assert await asyncio.to_thread(clock.held.wait, GATE_TIMEOUT)
        screen.refresh_trend()  # the trend's timer, called at once (no waiting on its period)
        await pilot.pause()
        assert "Level 3/5: u 50 %" in text_of(screen, "#schedule-level")
        # Two levels done and 699 samples into the third, on the schedule's own time axis
        # (each level's run starts one sample after the last one's end).
        t, _, u, _ = screen.trend.snapshot()
        assert t.size == 2 * 1201 + 699
        assert t[-1] == pytest.approx(2 * (60.0 + 0.05) + 698 * 0.05)
        assert u[-1] == pytest.approx(50.0 + planned.steps[2])
        plot_u = screen.query_one("#schedule-plot-u", SignalPlot)
        assert plot_u.display and plot_u.series[0].y.size == t.size
        assert not screen.query_one("#schedule-form").display  # its rows go to the trend
        clock.release.set()
        await finish(pilot)
        schedule = screen.schedule
        assert schedule is not None and not schedule.failures
        assert [entry.input_level for entry in schedule.entries] == [20, 35, 50, 65, 80]
        assert [entry.step for entry in schedule.entries] == list(planned.steps)
        assert all(not entry.warnings for entry in schedule.entries)
        rig = plant.inner.rig  # type: ignore[attr-defined]
        for entry in schedule.entries:
            chord = (
                rig.steady_state_ph(entry.input_level + entry.step)
                - rig.steady_state_ph(entry.input_level)
            ) / entry.step
            assert entry.K == pytest.approx(chord, rel=0.05, abs=0.002), entry.input_level
            # The transport delay of the rig is d = 1.5 s; the two-point d includes the lag's
            # apparent delay, so it is never shorter than the transport delay less a sample.
            assert entry.d >= 1.5 - 0.05
        # The equivalence point (u = 50 %) has by far the largest gain: the reason for a schedule.
        gains = {entry.input_level: entry.K for entry in schedule.entries}
        assert max(gains, key=lambda level: gains[level]) == 50
        rows = table_rows(screen)
        assert [row[0] for row in rows] == ["20", "35", "50", "65", "80"]
        assert rows[2][3] == f"{gains[50]:.4g}"
        status = text_of(screen, "#schedule-status")
        assert "Done: 5 model(s) by two-point" in status and "|K| from" in status
        # The warnings of the highlighted row are shown in full.
        assert text_of(screen, "#schedule-detail").startswith("u = 20")
        # The plant was left at its operating input after every level.
        assert plant.writes[-1] == pytest.approx(plant.info.operating_input)
        await pilot.press("escape")
        await pilot.pause()
        assert results == [schedule]


async def test_bad_values_are_shown_kept_and_never_start(tmp_path: Path) -> None:
    app, plant = build_app(tmp_path, plant_spec="ph:seed=1")
    async with app.run_test(size=SIZE) as pilot:
        screen, _ = await open_schedule(pilot)
        for key, text, fragment in (
            ("levels", "20 x 50", "'x' is not a number"),
            ("levels", "101", "outside the limits"),
            ("step", "0", "non-zero"),
            ("step", "abc", "not a number"),
            ("settle", "-5", "> 0 s"),
            ("record", "y", "not a number"),
        ):
            good = screen.query_one(f"#field-{key}", Input).value
            await set_field(pilot, screen, key, text)
            assert fragment in text_of(screen, f"#error-{key}"), key
            assert screen.query_one(f"#field-{key}", Input).has_class("-invalid")
            assert screen.query_one(f"#field-{key}", Input).value == text
            assert "Fix the fields" in text_of(screen, "#schedule-status")
            await pilot.press("ctrl+r")
            await pilot.pause()
            assert not screen.running and screen.schedule is None
            screen.query_one(f"#field-{key}", Input).value = good
            await pilot.pause()
            assert text_of(screen, f"#error-{key}") == ""
        # A valid form whose plan is being made cannot start either: read and started at once,
        # before the planner's thread could report (no await between the two).
        screen.query_one("#field-settle", Input).value = "20"
        screen._check()
        assert screen.planning is None
        assert "Planning each level's step" in text_of(screen, "#schedule-status")
        screen.action_start()
        assert not screen.running
        await settle(pilot)
        assert screen.planning is not None and screen.planning.form == screen.form
        # Nothing ran: the only input written is the operating input the watch at rest held.
        assert set(plant.writes) == {plant.info.operating_input}
        assert screen.recording is None and screen.schedule is None


async def test_escape_stops_after_the_current_level(tmp_path: Path) -> None:
    # Three levels of 2 s each at 0.05 s: 41 samples a level; hold inside the second.
    clock = HoldingClock(hold_at=60)
    app, plant = build_app(tmp_path, plant_spec="ph:seed=1")
    async with app.run_test(size=SIZE) as pilot:
        screen, results = await open_schedule(pilot, clock)
        await set_field(pilot, screen, "levels", "40 50 60")
        await set_field(pilot, screen, "step", "5")  # the operator's, for every level
        await set_field(pilot, screen, "settle", "1")
        await set_field(pilot, screen, "record", "1")
        await start(pilot)
        assert await asyncio.to_thread(clock.held.wait, 10.0)
        await pilot.pause()
        assert screen.running
        # frozen while the schedule samples its plant, thawed when it ends (tdid_tui.core.heap)
        assert LIVE_RUN_HEAP.holds == 1 and gc.get_freeze_count() > 0
        await pilot.press("escape")
        await pilot.pause()
        assert "Stopping after this level" in text_of(screen, "#schedule-status")
        clock.release.set()
        await finish(pilot)
        assert LIVE_RUN_HEAP.holds == 0 and gc.get_freeze_count() == 0
        schedule = screen.schedule
        # The first level is done; the second's run was stopped: listed, but not a point done.
        assert schedule is not None and len(schedule.entries) + len(schedule.failures) == 1
        assert "Stopped after 1/3" in text_of(screen, "#schedule-status")
        rows = table_rows(screen)
        assert [row[0] for row in rows] == ["40", "50"]
        assert "aborted by the operator" in rows[1][-1]
        assert plant.writes[-1] == pytest.approx(plant.info.operating_input)
        await pilot.press("escape")
        await pilot.pause()
        assert results == [schedule]


async def test_a_level_without_response_is_listed_as_failed(tmp_path: Path) -> None:
    # A 0.01 step under 0.2 noise: the two-point method sees no response at any level.
    app, _ = build_app(tmp_path, plant_spec="fopdt:K=1,tau=1,d=1,noise=0.2,seed=1,umin=0,umax=10")
    async with app.run_test(size=SIZE) as pilot:
        screen, _ = await open_schedule(pilot)
        await set_field(pilot, screen, "levels", "2 5")
        await set_field(pilot, screen, "step", "0.01")
        await set_field(pilot, screen, "settle", "5")
        await set_field(pilot, screen, "record", "10")
        await settle(pilot)
        # The operator's step is checked as a planned one would be: it warns, and runs.
        assert "2 of your steps warn" in text_of(screen, "#schedule-status")
        await start(pilot)
        await finish(pilot)
        schedule = screen.schedule
        assert schedule is not None and not schedule.entries and len(schedule.failures) == 2
        rows = table_rows(screen)
        assert [row[0] for row in rows] == ["2", "5"]
        assert all("no response" in row[-1] for row in rows)
        assert "2 failed" in text_of(screen, "#schedule-status")
        assert "the method failed" in text_of(screen, "#schedule-detail")


async def test_both_directions_doubles_the_points(tmp_path: Path) -> None:
    app, _ = build_app(tmp_path, plant_spec="ph:seed=1")
    async with app.run_test(size=SIZE) as pilot:
        screen, _ = await open_schedule(pilot)
        await set_field(pilot, screen, "levels", "30 70")
        await set_field(pilot, screen, "step", "5")
        await set_field(pilot, screen, "settle", "10")
        await set_field(pilot, screen, "record", "15")
        screen.query_one("#schedule-both", Checkbox).value = True
        await settle(pilot)
        assert "4 operating point(s)" in text_of(screen, "#schedule-status")
        await start(pilot)
        await finish(pilot)
        schedule = screen.schedule
        assert schedule is not None
        assert sorted((e.input_level, e.step) for e in schedule.entries) == [
            (30, -5),
            (30, 5),
            (70, -5),
            (70, 5),
        ]


async def test_a_failing_device_ends_the_schedule_on_screen(tmp_path: Path) -> None:
    app, _ = build_app(tmp_path, plant_spec="ph:seed=1")
    # The watch at rest before the plan takes its samples first; the run dies 30 reads later.
    failing = FailingPlant(plant_from_spec("ph:seed=1"), fail_at=rest_samples(0.05) + 30)
    async with app.run_test(size=SIZE) as pilot:
        results: list[GainSchedule | None] = []
        services = app.services
        screen = ScheduleScreen(
            services.runs, services.preferences, plant=failing, clock=SimulatedClock()
        )
        pilot.app.push_screen(screen, results.append)
        await settle(pilot)
        await set_field(pilot, screen, "step", "5")
        await set_field(pilot, screen, "settle", "1")
        await set_field(pilot, screen, "record", "1")
        await start(pilot)
        await finish(pilot)
        assert not screen.running and screen.schedule is None
        status = text_of(screen, "#schedule-status")
        assert "Gain schedule failed" in status and "no reply" in status
        # The runner returned the plant to its safe input before the error reached the screen.
        assert failing.writes[-1] == pytest.approx(failing.info.safe_input)
        assert app.screen is screen
        assert screen.finished.is_set()
    # The session says so too: the schedule failed; the level's run died at its 31st read,
    # after the approach (k < 16: the window starts 0.2 s before the step at 1 s) had ended,
    # so the window record holds the 14 samples before the fault and is marked failed. The
    # point is listed with the device's failure and both its records (as tdid schedule does).
    with Session.open(tmp_path / "session.tdid") as session:
        (stored,) = session.schedules()
        assert stored.status == "failed"
        (point,) = stored.points
        assert point.entry is None and point.input_level == 20.0
        assert point.failure is not None and point.failure.startswith("device failure: no reply")
        records = session.experiments()
        assert [point.approach_experiment_id, point.experiment_id] == [r.id for r in records]
        assert [r.status for r in records] == ["completed", "failed"]
        assert records[1].reason is not None and "no reply" in records[1].reason
        assert (records[0].samples, records[1].samples) == (16, 14)


async def test_the_schedule_is_recorded_in_the_session_as_it_goes(tmp_path: Path) -> None:
    app, _ = build_app(tmp_path, plant_spec="ph:seed=1")
    async with app.run_test(size=SIZE) as pilot:
        screen, _ = await open_schedule(pilot)
        await set_field(pilot, screen, "levels", "20 50 80")
        await set_field(pilot, screen, "step", "5")
        await set_field(pilot, screen, "settle", "10")
        await set_field(pilot, screen, "record", "15")
        await start(pilot)
        await finish(pilot)
        schedule = screen.schedule
        assert schedule is not None and len(schedule.entries) == 3
        assert screen.finished.is_set()
        assert "Saved as schedule 1 of the session" in text_of(screen, "#schedule-status")
        # Kc and Ti of each point are shown (SIMC PI), like the stored tuning below.
        rows = table_rows(screen)
        kc = {entry.input_level: local_tuning(entry)["Kc"] for entry in schedule.entries}
        assert [row[8] for row in rows] == [f"{kc[level]:.3g}" for level in (20, 50, 80)]
        # The session browser lists the schedule's runs like any others; Enter on the second
        # level's step window re-identifies it from the file: the same model, exactly.
        await pilot.press("escape")
        await pilot.pause()
        app.open_browser(tmp_path)
        await pilot.pause()
        browser = app.screen
        assert isinstance(browser, BrowserScreen)
        await pilot.press("enter")  # the only session file: this console's
        await pilot.pause()
        table = browser.query_one("#browser-table", DataTable)
        specs = [str(table.get_row_at(index)[1]) for index in range(table.row_count)]
        window_spec = LevelWindow.of(10.0, 15.0, 0.05).step_spec(5.0)
        assert specs == [
            "step:amplitude=-30.0,start=0.0",
            window_spec,
            "data",
            window_spec,
            "step:amplitude=30.0,start=0.0",
            window_spec,
        ]
        table.move_cursor(row=3)
        await pilot.press("enter")
        await finish(pilot)
        assert isinstance(app.screen, ResultsScreen)
        result = app.screen.outcome.analysis.result
        assert result is not None and result.model.as_dict() == schedule.entries[1].model
        reused = app.screen.outcome.analysis.model_id
    h = 0.05
    window = LevelWindow.of(10.0, 15.0, h)
    total = round(25.0 / h) + 1
    with Session.open(tmp_path / "session.tdid") as session:
        (stored,) = session.schedules()
        assert stored.status == "completed" and stored.method == "two-point"
        assert stored.plan["levels"] == [20.0, 50.0, 80.0] and stored.plan["sample_period"] == h
        assert stored.plan["step"] == 5.0 and stored.plan["steps"] == [5.0, 5.0, 5.0]
        records = {r.id: r for r in session.experiments()}
        assert len(records) == 6  # approach + step window per level
        for point, entry in zip(stored.points, schedule.entries, strict=True):
            assert point.entry == entry.as_dict() and point.failure is None
            assert point.tuning == local_tuning(entry)
            approach = records[point.approach_experiment_id or 0]
            step = records[point.experiment_id or 0]
            assert approach.status == step.status == "completed"
            assert approach.samples == window.first
            assert step.samples == total - window.first
            assert step.spec == window.step_spec(5.0) and step.initial_input == entry.input_level
            # The move from the rig's operating input (50 %) to the level; none at 50 %.
            move = entry.input_level - 50.0
            expected = f"step:amplitude={move!r},start=0.0" if move else "data"
            assert approach.spec == expected
            samples = session.samples(step.id)
            assert samples.t[0] == 0.0 and samples.u[0] == entry.input_level
            assert samples.u[-1] == entry.input_level + 5.0
            model, *again = session.models(step.id)
            assert model.id == point.model_id and model.result == entry.result
            # The browser's re-identification of the second window is the schedule's model
            # exactly: reused, not stored a second time (issue 14).
            assert again == []
        assert reused == stored.points[1].model_id
        # The session report shows the stored table.
        from sessions.report import markdown_report

        assert "## Gain schedule 1" in markdown_report(session)


async def test_ctrl_q_mid_schedule_restores_the_input_and_keeps_the_levels_done(
    tmp_path: Path,
) -> None:
    # Levels of 1 s + 1 s at 0.05 s: 41 samples each. The gate holds the second level (u = 60)
    # 30 samples in, after its step to 65 (the window starts at k = 16, the step at k = 20).
    clock = GatedClock(free_samples=41 + 30)
    app, plant = build_app(tmp_path, plant_spec="ph:seed=1", clock=clock)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await pilot.press("f6")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, ScheduleScreen)
        await set_field(pilot, screen, "levels", "40 60 80")
        await set_field(pilot, screen, "step", "5")
        await set_field(pilot, screen, "settle", "1")
        await set_field(pilot, screen, "record", "1")
        await start(pilot)
        assert await asyncio.to_thread(clock.gated.wait, 10.0)
        assert not screen.finished.is_set() and screen in app.running_screens()
        assert plant.writes[-1] == pytest.approx(65.0)
        # Already in the file while the second level runs: the first level, whole (a process
        # killed now would keep it; the recorder commits the running level every 0.5 s).
        with Session.open(tmp_path / "session.tdid") as reader:
            (running,) = reader.schedules()
            assert running.status == "running" and running.stopped_at is None
            assert [p.input_level for p in running.points] == [40.0]
            assert [r.status for r in reader.experiments()[:2]] == ["completed", "completed"]
            assert len(reader.models()) == 1
        await pilot.press("ctrl+q")
        await pilot.pause()
    assert app.return_code == 0
    assert screen.finished.is_set()
    # Left at the safe input (the rig's 50 %) by the runner, before the session was closed.
    assert plant.writes[-1] == pytest.approx(plant.info.safe_input)
    assert plant.closed >= 1
    window = LevelWindow.of(1.0, 1.0, 0.05)
    with Session.open(tmp_path / "session.tdid") as session:
        (stored,) = session.schedules()
        assert stored.status == "stopped"
        done, aborted = stored.points
        assert done.entry is not None and done.input_level == 40.0 and done.model_id is not None
        assert aborted.entry is None and aborted.input_level == 60.0
        assert aborted.failure is not None and "aborted by the operator" in aborted.failure
        records = {r.id: r for r in session.experiments()}
        assert len(records) == 4
        assert records[aborted.approach_experiment_id or 0].status == "completed"
        cut = records[aborted.experiment_id or 0]
        assert cut.status == "aborted" and cut.samples == 30 - window.first
        assert session.samples(cut.id).u[-1] == pytest.approx(65.0)
