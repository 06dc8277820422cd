"""Pilot tests driving the console's whole flow on the seeded simulated PT326 at 80×24.

Reference values: the PT326 preset's nominal model is K = 1.1, τ = 0.6 s, d = 0.26 s (Kealy 2003,
eq. 3.29) with the static input curve f(u) = u − 0.02(u − u0)², so a +1 V step sees the gain
1.1·(1 − 0.02) = 1.078 exactly (drivers/simulated.py). The two-point method is exact for a
FOPDT; with 0.01 V noise and 2.44 mV quantization on a 1.08 V response the estimates move by
about 1 % (K) and one sample period (τ, d), hence the tolerances below.
"""

from __future__ import annotations

import asyncio
import gc
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from textual.pilot import Pilot
from textual.widgets import DataTable, Input, Static

from engine.identification import load_all
from engine.tuning import suggest
from sessions import Session
from tdid_tui.app import TdidApp
from tdid_tui.core.forms import SAFETY_FIELDS, methods_for_kind, runnable_kind
from tdid_tui.core.heap import LIVE_RUN_HEAP
from tdid_tui.screens.compare import CompareScreen
from tdid_tui.screens.help import HelpScreen
from tdid_tui.screens.methods import MethodScreen
from tdid_tui.screens.results import ResultsScreen
from tdid_tui.screens.run import RunScreen
from tdid_tui.screens.setup import SetupScreen
from tdid_tui.screens.tuning import TuningScreen
from tdid_tui.widgets.suggestion_table import SuggestionTable
from tests.support.console import GatedClock, RecordingPlant, build_app
from tests.support.paths import on_top
from tests.support.pilot import settle

SIZE = (80, 24)


def static_text(app: TdidApp, selector: str) -> str:
    return str(app.screen.query_one(selector, Static).render())


async def set_field(pilot: Pilot[int], key: str, text: str) -> None:
    field = pilot.app.screen.query_one(f"#field-{key}", Input)
    field.value = text
    await pilot.pause()


async def test_whole_flow_step_to_model_to_tuning(tmp_path: Path) -> None:
    app, plant = build_app(tmp_path, tuning_metrics=True)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        assert isinstance(app.screen, SetupScreen)
        assert "Simulated PT326" in app.title
        await set_field(pilot, "amplitude", "1")
        await pilot.press("enter")  # Enter in a field starts the run
        await settle(pilot)
        assert isinstance(app.screen, ResultsScreen)
        outcome = app.screen.outcome
        assert outcome.run.completed
        assert outcome.run.t.size == 301  # 6 s at 0.02 s, both ends included
        result = outcome.analysis.result
        assert result is not None
        model = result.model.as_dict()
        assert model["K"] == pytest.approx(1.078, rel=0.02)
        assert model["tau"] == pytest.approx(0.6, abs=0.03)
        assert model["d"] == pytest.approx(0.26, abs=0.02)
        summary = static_text(app, "#results-summary")
        assert "FOPDT" in summary and "Fit" in summary
        # The table shows every suggestion the tuning engine gives for this model, with the
        # closed-loop metrics the engine computes for it (added after the first display).
        table = app.screen.query_one(SuggestionTable)
        expected = {s.rule.id for s in suggest(result.model)}
        assert {row.rule.id for row in table.suggestions} == expected
        assert table.row_count == len(expected)
        assert {"zn-rc-pi", "simc-pi"} <= expected
        assert outcome.evaluated
        simc = next(row for row in table.suggestions if row.rule.id == "simc-pi")
        # SIMC with τc = d: Ms about 1.6 (Skogestad 2003); the engine's own figure is shown.
        assert simc.metrics["Ms"] == pytest.approx(1.6, abs=0.15)
        headers = [str(column.label) for column in table.columns.values()]
        # At 80 columns the most telling metrics fit without scrolling sideways (the rest are
        # in the details and on a wider terminal: test_console_tuning_units).
        assert "Ms" in headers and "÷best" in headers
        assert table.virtual_size.width <= table.size.width
        assert "computing" not in static_text(app, "#results-tuning-title")
        assert "session.tdid" in static_text(app, "#results-run")
        await pilot.press("ctrl+q")
    assert app.return_code == 0
    # The run and the model are in the session file.
    with Session.open(tmp_path / "session.tdid") as session:
        (record,) = session.experiments()
        assert record.status == "completed"
        assert record.samples == 301
        assert record.spec == "step:amplitude=1,start=1"
        assert [m.method for m in session.models()] == ["two-point"]
    # Input restored at the end of the run, and the plant closed on quit.
    assert plant.writes[-1] == pytest.approx(2.5)
    assert 3.5 in plant.writes
    assert plant.closed >= 1


async def wait_gated(clock: GatedClock) -> None:
    assert await asyncio.to_thread(clock.gated.wait, 10.0), "the run never reached the gate"


async def test_escape_aborts_mid_run_keeps_samples_and_restores_input(tmp_path: Path) -> None:
    clock = GatedClock(free_samples=60)
    app, plant = build_app(tmp_path, clock=clock)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await set_field(pilot, "start", "0.4")
        await pilot.press("ctrl+r")
        await wait_gated(clock)
        await pilot.pause()
        assert isinstance(app.screen, RunScreen)
        # while the plant is sampled the heap is frozen (short collections, tdid_tui.core.heap)
        assert LIVE_RUN_HEAP.holds == 1 and gc.get_freeze_count() > 0
        await pilot.press("escape")
        await settle(pilot)
        assert isinstance(app.screen, ResultsScreen)
        assert LIVE_RUN_HEAP.holds == 0 and gc.get_freeze_count() == 0
        outcome = app.screen.outcome
        assert outcome.run.status == "aborted"
        assert outcome.run.t.size == 60
        assert "aborted" in static_text(app, "#results-run")
        await pilot.press("ctrl+q")
    # The step (2.5 → 3.5 V at 0.4 s) was applied, then the input went back to 2.5 V.
    assert plant.writes[20] == pytest.approx(3.5)
    assert plant.writes[-1] == pytest.approx(2.5)
    with Session.open(tmp_path / "session.tdid") as session:
        (record,) = session.experiments()
        assert record.status == "aborted"
        assert record.samples == 60
        assert session.samples(record.id).t.size == 60


async def test_ctrl_q_mid_run_restores_input_and_quits(tmp_path: Path) -> None:
    clock = GatedClock(free_samples=80)
    app, plant = build_app(tmp_path, clock=clock)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await set_field(pilot, "start", "0.2")
        await pilot.press("ctrl+r")
        await wait_gated(clock)
        await pilot.press("ctrl+q")
        await pilot.pause()
    assert app.return_code == 0
    # The runner restored the input itself (before close), and the plant was closed.
    assert plant.writes[-1] == pytest.approx(2.5)
    assert max(plant.writes) == pytest.approx(3.5)
    assert plant.closed >= 1
    with Session.open(tmp_path / "session.tdid") as session:
        (record,) = session.experiments()
        assert record.status == "aborted"
        assert record.samples == 80


@pytest.mark.parametrize(
    ("key", "text", "message"),
    [
        ("amplitude", "abc", "'abc' is not a number"),
        ("amplitude", "9", "goes to 11.5 V; limits 0–10 V"),
        ("amplitude", "0", "amplitude= must be non-zero"),
        ("start", "-1", "start= must be >= 0"),
        ("start", "7", "before the end of the run"),
        ("duration", "-2", "between 0 and"),
        ("duration", "ten", "not a number of seconds"),
        ("sample_period", "0", "at least 0.001 s"),
        ("sample_period", "5", "at most half the duration"),
        ("sample_period", "nan", "not a number of seconds"),
        ("output_high", "hot", "'hot' is not a number"),
        ("max_input_rate", "-1", "must be > 0"),
    ],
)
async def test_bad_values_are_shown_and_never_start_a_run(
    tmp_path: Path, key: str, text: str, message: str
) -> None:
    app, plant = build_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await set_field(pilot, key, text)
        error = static_text(app, f"#error-{key}")
        assert message in error
        assert app.screen.query_one(f"#field-{key}", Input).has_class("-invalid")
        assert "Fix the fields" in static_text(app, "#setup-summary")
        await pilot.press("ctrl+r")
        await pilot.pause()
        assert isinstance(app.screen, SetupScreen)
        assert app.screen.focused is app.screen.query_one(f"#field-{key}", Input)
        # Correcting the value makes the form valid again.
        await set_field(
            pilot, key, {"amplitude": "1", "start": "1", "duration": "6"}.get(key, "0.02")
        )
        assert static_text(app, f"#error-{key}") == ""
        assert "Ready" in static_text(app, "#setup-summary")
    assert plant.writes == []
    assert not (tmp_path / "session.tdid").exists()


async def test_typing_into_fields_with_the_keyboard(tmp_path: Path) -> None:
    """Keys typed into a field (not set programmatically) are validated as they come."""
    app, _ = build_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await pilot.press("end", "backspace", *"1.5x")  # the amplitude field has focus
        assert "'1.5x' is not a number" in static_text(app, "#error-amplitude")
        await pilot.press("backspace")
        assert static_text(app, "#error-amplitude") == ""
        await pilot.press("tab", "end", "backspace", "0", ".", "5")
        assert app.screen.query_one("#field-start", Input).value == "0.5"
        assert "step:amplitude=1.5,start=0.5" in static_text(app, "#setup-summary")


async def test_help_on_every_screen(tmp_path: Path) -> None:
    app, _ = build_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await pilot.press("f1")
        assert isinstance(app.screen, HelpScreen)
        assert "Experiment settings" in app.screen.text
        await pilot.press("escape")
        assert isinstance(app.screen, SetupScreen)
        await pilot.press("ctrl+r")
        await settle(pilot)
        await pilot.press("f1")
        assert isinstance(app.screen, HelpScreen)
        assert "# Result" in app.screen.text
        await pilot.press("escape")
        assert isinstance(app.screen, ResultsScreen)


async def test_tuning_details_and_record_choice(tmp_path: Path) -> None:
    app, _ = build_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await pilot.press("ctrl+r")
        await settle(pilot)
        table = app.screen.query_one(SuggestionTable)
        first = table.suggestions[0]
        await pilot.press("enter")
        assert isinstance(app.screen, TuningScreen)
        assert first.rule.name in static_text(app, "#tuning-text")
        await pilot.press("r")
        await pilot.pause()
        assert isinstance(app.screen, ResultsScreen)
    with Session.open(tmp_path / "session.tdid") as session:
        (tuning,) = session.tunings()
        (model,) = session.models()
        assert tuning.rule_id == first.rule.id
        assert tuning.model_id == model.id
        assert tuning.settings["Kc"] == pytest.approx(first.as_dict()["Kc"])


async def test_filter_suggestions_by_controller(tmp_path: Path) -> None:
    app, _ = build_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await pilot.press("ctrl+r")
        await settle(pilot)
        table = app.screen.query_one(SuggestionTable)
        everything = list(table.suggestions)
        await pilot.press("f")  # all -> P
        assert all(s.rule.controller == "P" for s in table.suggestions)
        assert len(table.suggestions) == sum(s.rule.controller == "P" for s in everything)
        await pilot.press("f")  # P -> PI
        assert {s.rule.id for s in table.suggestions} == {
            s.rule.id for s in everything if s.rule.controller == "PI"
        }
        assert "only PI" in static_text(app, "#results-tuning-title")


@pytest.fixture
def two_step_methods(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """A registry of two step methods: two-point and a copy of it under another id.

    The comparison is about the console applying whatever is registered; the prediction-error
    methods of the full registry take seconds each, which a Pilot test does not need.
    """
    import engine.identification as identification
    import engine.identification.base as base

    methods = load_all()
    two_point = methods["two-point"]
    copy = replace(two_point, id="two-point-copy", name="Two-point (copy)")
    registry = {"two-point": two_point, "two-point-copy": copy}
    monkeypatch.setattr(base, "METHODS", registry)
    monkeypatch.setattr(identification, "METHODS", registry)
    return list(registry)


async def test_compare_every_method_on_the_same_data(
    tmp_path: Path, two_step_methods: list[str]
) -> None:
    app, _ = build_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await pilot.press("ctrl+r")
        await settle(pilot)
        results = app.screen
        assert isinstance(results, ResultsScreen)
        await pilot.press("c")
        await settle(pilot)
        assert isinstance(app.screen, CompareScreen)
        table = app.screen.query_one("#compare-table", DataTable)
        assert [info.id for info in methods_for_kind("step")] == two_step_methods
        assert [table.get_row_at(i)[0] for i in range(table.row_count)] == two_step_methods
        compare = app.screen
        comparisons = compare.outcome.comparisons
        assert comparisons is not None
        # Same data, same formulas: the copy finds the very same model.
        first, second = compare.outcome.analysis, comparisons[0]
        assert first is results.outcome.analysis
        assert first.result is not None and second.result is not None
        assert first.result.model == second.result.model
        await pilot.press("escape")
        await pilot.pause()
        assert on_top(app, results)
        # The worker returned the comparison; the result screen took it over when it closed.
        assert results.outcome.comparisons == comparisons
    with Session.open(tmp_path / "session.tdid") as session:
        assert [m.method for m in session.models()] == two_step_methods


async def test_method_chooser_lists_the_registry_and_rebuilds_the_form(tmp_path: Path) -> None:
    from engine.experiments import EXPERIMENT_KINDS

    runnable = [info for info in load_all().values() if runnable_kind(info) is not None]
    app, _ = build_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await pilot.press("f2")
        assert isinstance(app.screen, MethodScreen)
        table = app.screen.query_one("#methods-table", DataTable)
        assert table.row_count == len(runnable)
        other = next((i for i in runnable if runnable_kind(i) != "step"), None)
        if other is None:
            pytest.skip("only step methods are registered")
        table.move_cursor(row=runnable.index(other))
        await pilot.press("enter")
        await pilot.pause()
        assert isinstance(app.screen, SetupScreen)
        assert app.screen.method == other.id
        kind = runnable_kind(other)
        assert kind is not None
        fields = [w.id for w in app.screen.query(".setup-input")]
        parameters = EXPERIMENT_KINDS[kind].parameters
        options = [f"option-{key}" for key in other.options]
        keys = (*parameters, "duration", "sample_period", *options, *SAFETY_FIELDS)
        assert fields == [f"field-{k}" for k in keys]


async def test_new_run_goes_back_to_the_settings_and_keeps_the_session(tmp_path: Path) -> None:
    app, _ = build_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await pilot.press("ctrl+r")
        await settle(pilot)
        await pilot.press("n")
        await pilot.pause()
        assert isinstance(app.screen, SetupScreen)
        await set_field(pilot, "amplitude", "-1")
        await pilot.press("ctrl+r")
        await settle(pilot)
        assert isinstance(app.screen, ResultsScreen)
        assert app.screen.outcome.experiment_id == 2
        result = app.screen.outcome.analysis.result
        assert result is not None
        # A −1 V step sees the gain 1.1·(1 + 0.02) = 1.122 on the preset's input curve.
        assert result.model.as_dict()["K"] == pytest.approx(1.122, rel=0.02)


async def test_started_settings_are_remembered(tmp_path: Path) -> None:
    app, _ = build_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await set_field(pilot, "amplitude", "0.5")
        await pilot.press("ctrl+r")
        await settle(pilot)
    from tdid_tui.config import load_settings

    settings, note = load_settings(tmp_path / "config" / "console.json")
    assert note is None
    assert settings.step_amplitude == 0.5


async def test_no_color_plots_use_distinct_markers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("NO_COLOR", "1")
    app, _ = build_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        assert app.no_color
        await pilot.press("ctrl+r")
        await settle(pilot)
        plot_text = app.screen.query_one("#results-plot").render()
        text = str(plot_text)
        assert "•" in text and "+" in text  # data and model told apart without colour


def test_recording_plant_satisfies_the_plant_protocol() -> None:
    from drivers.registry import plant_from_spec
    from engine.plant import Plant

    assert isinstance(RecordingPlant(plant_from_spec("pt326")), Plant)


async def test_tuning_preview_of_a_pi_loop_settles_at_the_setpoint(tmp_path: Path) -> None:
    """The preview is the engine's closed loop around the identified model. With integral
    action the setpoint response ends at 1 and the load response at 0 (final value theorem);
    the engine extends the horizon until both have settled, so 1e-3 is ample."""
    app, _ = build_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await pilot.press("ctrl+r")
        await settle(pilot)
        table = app.screen.query_one(SuggestionTable)
        ids = [row.rule.id for row in table.suggestions]
        table.move_cursor(row=ids.index("simc-pi"))
        await pilot.press("enter")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, TuningScreen)
        preview = screen.preview
        assert preview is not None
        assert preview.y_setpoint[-1] == pytest.approx(1.0, abs=1e-3)
        assert preview.y_load[-1] == pytest.approx(0.0, abs=1e-3)
        assert screen.query_one("#tuning-plot").series  # type: ignore[attr-defined]


async def test_output_trip_aborts_the_run_and_restores_the_input(tmp_path: Path) -> None:
    """A +1 V step takes the PT326 output from 2.75 V towards 3.83 V (K·0.98 = 1.078 V), so a
    3.2 V high trip must fire during the rise, well inside the 6 s run."""
    app, plant = build_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await set_field(pilot, "output_high", "3.2")
        assert "trip y > 3.2" in static_text(app, "#setup-summary")
        await pilot.press("ctrl+r")
        await settle(pilot)
        assert isinstance(app.screen, ResultsScreen)
        run = app.screen.outcome.run
        assert run.status == "aborted"
        assert run.reason is not None and "above the high trip 3.2" in run.reason
        assert run.t.size < 301
        assert run.y[-1] > 3.2
    assert plant.writes[-1] == pytest.approx(2.5)


async def test_theme_toggle_is_remembered(tmp_path: Path) -> None:
    app, _ = build_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        assert app.current_theme.dark
        await pilot.press("ctrl+t")
        assert not app.current_theme.dark
    from tdid_tui.config import load_settings

    settings, _ = load_settings(tmp_path / "config" / "console.json")
    assert settings.theme == "textual-light"


def first_method_per_kind() -> list[str]:
    """One registered method for each experiment kind the console can run."""
    chosen: dict[str, str] = {}
    for info in load_all().values():
        kind = runnable_kind(info)
        if kind is not None and kind != "prbs":
            chosen.setdefault(kind, info.id)
    return list(chosen.values())


@pytest.mark.parametrize("method", first_method_per_kind())
async def test_every_experiment_family_runs_end_to_end_with_its_defaults(
    tmp_path: Path, method: str
) -> None:
    """Choose the method with F2, start with the form's defaults, and reach the result: a model
    or the method's one-line reason, never a crash; the run is in the session."""
    methods = [info for info in load_all().values() if runnable_kind(info) is not None]
    app, plant = build_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await pilot.press("f2")
        table = app.screen.query_one("#methods-table", DataTable)
        table.move_cursor(row=[info.id for info in methods].index(method))
        await pilot.press("enter")
        await pilot.pause()
        assert isinstance(app.screen, SetupScreen) and app.screen.method == method
        assert "Ready" in static_text(app, "#setup-summary"), app.screen.errors
        await pilot.press("ctrl+r")
        await settle(pilot)
        assert isinstance(app.screen, ResultsScreen)
        outcome = app.screen.outcome
        assert outcome.run.completed
        analysis = outcome.analysis
        assert (analysis.result is None) != (analysis.error is None)
        summary = static_text(app, "#results-summary")
        assert ("Fit" in summary) if analysis.result is not None else ("No model" in summary)
    assert plant.writes[-1] == pytest.approx(plant.info.operating_input)
    with Session.open(tmp_path / "session.tdid") as session:
        (record,) = session.experiments()
        assert record.status == "completed"
        assert record.kind == runnable_kind(load_all()[method])


async def test_device_failure_mid_run_is_shown_and_the_input_restored(tmp_path: Path) -> None:
    from drivers.registry import plant_from_spec
    from engine.plant import SimulatedClock
    from tdid_tui.app import make_app
    from tdid_tui.config import ConsoleSettings
    from tests.support.console import FailingPlant

    plant = FailingPlant(plant_from_spec("pt326:seed=1"), fail_at=100)
    app = make_app(
        plant=plant,
        session_path=tmp_path / "session.tdid",
        clock=SimulatedClock(),
        settings=ConsoleSettings(
            tuning_metrics=False, planned_defaults=False, parameter_uncertainty=False
        ),
        settings_path=tmp_path / "console.json",
    )
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await pilot.press("ctrl+r")
        await settle(pilot)
        assert isinstance(app.screen, RunScreen)
        assert app.screen.state == "failed"
        text = static_text(app, "#run-status")
        assert "Run failed" in text and "no reply from the analog input module" in text
        await pilot.press("escape")
        await pilot.pause()
        assert isinstance(app.screen, SetupScreen)
    # The step was on (start 1 s = sample 50) when the link died; the runner put it back.
    assert max(plant.writes) == pytest.approx(3.5)
    assert plant.writes[-1] == pytest.approx(2.5)
    with Session.open(tmp_path / "session.tdid") as session:
        (record,) = session.experiments()
        assert record.status == "failed"
        assert record.samples == 100


async def test_bode_and_nyquist_of_a_sweep_show_the_measured_points(tmp_path: Path) -> None:
    """At the lowest plotted frequency (0.01/(τ+d)) a FOPDT's |G| is K/√(1 + (ωτ)²), within
    0.01 % of K; the measured points are the method's own (details["frequency_response"])."""
    from tdid_tui.core.outcome import RunPlan
    from tdid_tui.screens.frequency import FrequencyScreen

    app, _ = build_app(tmp_path)
    spec = "sweep:amplitude=0.25,omegas=0.5 1 2 4 8,cycles=5,settle=2"
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        app.start_run(RunPlan("freq-fopdt", spec, 120.0, 0.02))
        await settle(pilot)
        assert isinstance(app.screen, ResultsScreen)
        result = app.screen.outcome.analysis.result
        assert result is not None
        await pilot.press("b")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, FrequencyScreen)
        data = screen.data
        params = result.model.as_dict()
        K, tau = params["K"], params["tau"]
        # The model curve is the exact |G| = K/√(1 + (ωτ)²) at the lowest plotted frequency.
        low = data.omega[0]
        assert abs(data.model[0]) == pytest.approx(K / np.sqrt(1.0 + (low * tau) ** 2), rel=1e-9)
        measured = result.details["frequency_response"]
        assert data.measured_omega.tolist() == pytest.approx(measured["omega"])
        assert np.abs(data.measured).tolist() == pytest.approx(measured["magnitude"])
        assert "measured point" in static_text(app, "#frequency-title")
        # A resize redraws the plot: it once crashed on plotext's own log axis (issue #209).
        await pilot.resize_terminal(100, 30)
        await pilot.pause()
        await pilot.press("t")
        await pilot.resize_terminal(*SIZE)
        await pilot.pause()
        assert isinstance(app.screen, FrequencyScreen)
        await pilot.press("escape")
        assert isinstance(app.screen, ResultsScreen)
