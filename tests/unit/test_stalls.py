"""Stalls, watchdog trips and the maximum duration: the record says what the plant got, when.

Issue 12, items 6 and 7. A stall is simulated without sleeping: the runner's clock jumps
forward (what a SIGSTOP, a swapped-out machine or a long reconnect looks like to tdid), and
where a device watchdog is involved the emulator is told its watchdog tripped, as the silence
would have made it.

Before the fix: the runner made up the missed samples in a burst stamped k·h (75 "samples"
after a 7-s TCLab stall), an ADAM module's watchdog trip went unnoticed (writes are accepted
again after it), an ICP trip at ``u0`` was cleared as an idle trip, and all three runs ended
``completed``; ``--max-duration`` below ``--duration`` ended ``completed`` as well.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from drivers.dcon import dcon_plant
from drivers.emulators.dcon import dcon_emulator
from drivers.emulators.tclab import TCLabEmulator
from drivers.registry import plant_from_spec
from engine.experiments import experiment_from_spec
from engine.plant import ListSink, MonotonicClock, PlantInfo, SimulatedClock
from engine.runner import SafetyLimits, run_experiment, unguarded_warning, watchdog_of
from engine.specs import parse_spec
from sessions import Session


class JumpClock(MonotonicClock):
    """Real time plus an offset a test can raise: a stall of tdid without a real sleep."""

    def __init__(self) -> None:
        self.offset = 0.0

    def now(self) -> float:
        return time.monotonic() + self.offset

    def sleep_until(self, deadline: float, cancel: threading.Event) -> None:
        super().sleep_until(deadline - self.offset, cancel)


class RealFake:
    """A 'real' (not simulated) plant with a stated watchdog, for the runner's logic alone.

    Its output is the sample count, so a skipped sample is visible in the record.
    """

    def __init__(self, watchdog: float | None = None, operating: float = 0.0) -> None:
        extra: dict[str, Any] = {}
        if watchdog is not None:
            extra["watchdog"] = {"kind": "hardware", "timeout": watchdog}
        self._info = PlantInfo(
            name="fake rig", driver="fake", spec="fake", input_min=0.0, input_max=10.0,
            input_unit="V", output_unit="V", operating_input=operating, safe_input=0.0,
            simulated=False, extra=extra,
        )  # fmt: skip
        self.reads = 0
        self.writes: list[float] = []

    @property
    def info(self) -> PlantInfo:
        return self._info

    def open(self, sample_period: float) -> None:
        pass

    def read(self) -> float:
        self.reads += 1
        return float(self.reads)

    def write(self, value: float) -> None:
        self.writes.append(value)

    def close(self) -> None:
        pass


class StallingClock(SimulatedClock):
    """A simulated clock that loses ``stall`` seconds once, after sample ``at``'s deadline."""

    def __init__(self, at: float, stall: float) -> None:
        super().__init__()
        self.at, self.stall, self.done = at, stall, False

    def sleep_until(self, deadline: float, cancel: threading.Event) -> None:
        super().sleep_until(deadline, cancel)
        if not self.done and deadline >= self.at - 1e-12:
            self.done = True
            self._now += self.stall


class EventSink(ListSink):
    def __init__(self) -> None:
        super().__init__()
        self.events: list[tuple[str, str]] = []

    def event(self, kind: str, message: str) -> None:
        self.events.append((kind, message))


# -- the runner alone ---------------------------------------------------------------------------
def test_a_stall_leaves_a_gap_under_true_time_stamps_not_a_burst() -> None:
    """0.1 s samples, a 7-s stall at t = 0.4: the 70 deadlines missed are not sampled; the next
    sample is the first deadline after the stall (t = 7.5), stamped with its own time."""
    plant, sink = RealFake(), EventSink()
    result = run_experiment(
        plant, experiment_from_spec("step:amplitude=4,start=0"), duration=10.0,
        sample_period=0.1, clock=StallingClock(at=0.4, stall=7.05), sink=sink,
    )  # fmt: skip
    assert result.status == "completed", result.reason
    gap = np.diff(result.t)
    assert np.sum(gap > 0.15) == 1  # one gap
    before = result.t[result.t < 1.0]
    after = result.t[result.t > 1.0]
    np.testing.assert_allclose(before, [0.0, 0.1, 0.2, 0.3])
    assert after[0] == pytest.approx(7.5)  # 0.4 + 7.05 = 7.45: next deadline 7.5
    assert np.all(result.lateness <= result.meta["max_lateness"])  # type: ignore[operator]
    # The run's record ends with what was confirmed about the input (issue 14).
    assert [kind for kind, _ in sink.events] == ["stall", "input-state"]
    assert "71 samples" in sink.events[0][1] and "gap" in sink.events[0][1]
    assert result.meta["stalls"] == [{"t": pytest.approx(0.4), "late": pytest.approx(7.05),
                                      "missed": 71.0}]  # fmt: skip
    # One read per recorded sample plus the stalled one (read, judged late, not recorded).
    assert plant.reads == result.t.size + 1


def test_a_stall_longer_than_the_watchdog_fails_the_run_before_it_writes_again() -> None:
    """The watchdog (1 s) has put the input at 0 V during a 4-s stall while 4 V was recorded:
    the record stops, the run is failed, and the heater is not driven again."""
    plant, sink = RealFake(watchdog=1.0), EventSink()
    result = run_experiment(
        plant, experiment_from_spec("step:amplitude=4,start=0"), duration=10.0,
        sample_period=0.1, clock=StallingClock(at=0.5, stall=4.0), sink=sink,
    )  # fmt: skip
    assert result.status == "failed" and "watchdog" in (result.reason or "")
    assert np.all(result.u == 4.0) and result.t[-1] == pytest.approx(0.4)
    assert plant.writes[-1] == 0.0 and plant.writes.count(4.0) == result.t.size
    assert sink.status == "failed"
    assert [kind for kind, _ in sink.events] == ["watchdog", "input-state"]


class SlowWriteFake(RealFake):
    """Writes that take ``busy`` s of the clock until ``until`` (a loaded moment), then none:
    a serial round trip varies, and the device re-arms its watchdog on receiving a command,
    before its reply is back."""

    def __init__(self, clock: SimulatedClock, busy: float, until: float, watchdog: float) -> None:
        super().__init__(watchdog=watchdog)
        self.clock, self.busy, self.until = clock, busy, until

    def write(self, value: float) -> None:
        super().write(value)
        if self.clock.now() < self.until:
            self.clock.sleep_until(self.clock.now() + self.busy, threading.Event())


def test_the_watchdog_gap_is_counted_from_the_write_sent_not_its_reply() -> None:
    """The write sent at t = 0.4 takes 0.08 s; a 0.43-s stall follows, and the next write is
    instant. The device went 0.53 s without a write, past its 0.5-s watchdog, though only
    0.45 s passed from reply to reply, and the sample is within its lateness bound
    (2h + 0.25 s = 0.45 s), so it is no stall.

    Before: the gap was counted from the replies, the trip went unseen and the run completed
    with 4 V recorded through a moment the watchdog held the input at 0 V (the guardian test's
    flake on a loaded machine: the guardian tripped 0.5 s after the last line it relayed).
    """
    clock = StallingClock(at=0.5, stall=0.43)
    plant = SlowWriteFake(clock, busy=0.08, until=0.5, watchdog=0.5)
    result = run_experiment(
        plant, experiment_from_spec("step:amplitude=4,start=0"), duration=2.0,
        sample_period=0.1, clock=clock,
    )  # fmt: skip
    assert result.status == "failed" and "watchdog" in (result.reason or "")
    assert "0.53 s since its last write was sent" in (result.reason or "")
    assert result.t[-1] == pytest.approx(0.4)


def test_a_stall_at_the_safe_input_changes_nothing_the_record_says() -> None:
    """Input 0 V (the safe value) through the stall: the watchdog's trip set it to what it was."""
    plant, sink = RealFake(watchdog=1.0), EventSink()
    result = run_experiment(
        plant, experiment_from_spec("step:amplitude=4,start=9"), duration=10.0,
        sample_period=0.1, clock=StallingClock(at=0.5, stall=4.0), sink=sink,
    )  # fmt: skip
    assert result.status == "completed" and result.u.max() == 4.0
    # The run's record ends with what was confirmed about the input (issue 14).
    assert [kind for kind, _ in sink.events] == ["stall", "input-state"]


def test_a_stall_at_a_non_zero_operating_input_is_not_an_idle_trip() -> None:
    """u0 = 3 V held (before the step) through a 3-s stall: the 1-s watchdog dropped it to 0."""
    plant = RealFake(watchdog=1.0, operating=3.0)
    result = run_experiment(
        plant, experiment_from_spec("step:amplitude=1,start=9"), duration=10.0,
        sample_period=0.1, clock=StallingClock(at=0.5, stall=3.0),
    )  # fmt: skip
    assert result.status == "failed" and np.all(result.u == 3.0)


def test_lateness_that_builds_up_is_a_slow_device_not_a_stall() -> None:
    """Each sample's I/O takes 1.6 periods: the lateness grows 0.06 s a sample, trips as too slow
    (never a stall that would hide it by skipping ahead)."""

    class SlowClock(SimulatedClock):
        def sleep_until(self, deadline: float, cancel: threading.Event) -> None:
            super().sleep_until(deadline, cancel)
            self._now += 0.0  # the I/O below advances it

    clock = SlowClock()
    plant = RealFake()
    original = plant.read

    def slow_read() -> float:
        clock._now += 0.16
        return original()

    plant.read = slow_read  # type: ignore[method-assign]
    result = run_experiment(
        plant, experiment_from_spec("step:amplitude=4,start=0"), duration=10.0,
        sample_period=0.1, clock=clock,
    )  # fmt: skip
    assert result.status == "aborted" and (result.reason or "").startswith(
        "the device is too slow"
    )
    assert "stalls" not in result.meta


def test_stalls_one_after_another_are_a_slow_device() -> None:
    """Read 0.1 s, write 0.2 s at 0.05-s samples (a slow server): each sample after a resync
    starts on time and the next one jumps past the bound. Skipping ahead every other sample
    would hide that; the second stall within 10 samples trips as too slow."""
    clock = SimulatedClock()
    plant = RealFake()
    read, write = plant.read, plant.write

    def slow_read() -> float:
        clock._now += 0.1
        return read()

    def slow_write(value: float) -> None:
        clock._now += 0.2
        write(value)

    plant.read = slow_read  # type: ignore[method-assign]
    plant.write = slow_write  # type: ignore[method-assign]
    result = run_experiment(
        plant, experiment_from_spec("step:amplitude=4,start=0"), duration=5.0,
        sample_period=0.05, clock=clock,
    )  # fmt: skip
    assert result.status == "aborted", result.reason
    assert (result.reason or "").startswith("the device is too slow for the sample period")
    assert len(result.meta["stalls"]) == 1  # type: ignore[arg-type]


def test_simulated_plants_have_no_stalls() -> None:
    """A simulated plant's time is its sample count: a late sample is still the next one."""
    plant = plant_from_spec("fopdt")
    plant.open(0.1)
    result = run_experiment(
        plant, experiment_from_spec("step"), duration=2.0, sample_period=0.1,
        clock=StallingClock(at=0.5, stall=5.0),
    )  # fmt: skip
    assert result.status == "completed" and result.t.size == 21


# -- item 7: --max-duration ---------------------------------------------------------------------
def test_max_duration_shorter_than_the_run_is_a_trip_at_its_limit() -> None:
    plant = plant_from_spec("fopdt:u0=0.5")
    plant.open(0.1)
    sink = ListSink()
    result = run_experiment(
        plant, experiment_from_spec("step:amplitude=1,start=0"), duration=10.0,
        sample_period=0.1, sink=sink, safety=SafetyLimits(max_duration=2.0),
    )  # fmt: skip
    assert result.status == "aborted" and sink.status == "aborted"
    assert "maximum duration 2 s" in (result.reason or "") and "10 s" in (result.reason or "")
    assert result.t[-1] == pytest.approx(2.0) and result.t.size == 21
    assert result.u[-1] == 0.5  # the tripping sample writes the safe input


def test_max_duration_at_least_the_run_changes_nothing() -> None:
    plant = plant_from_spec("fopdt")
    plant.open(0.1)
    result = run_experiment(
        plant, experiment_from_spec("step"), duration=2.0, sample_period=0.1,
        safety=SafetyLimits(max_duration=2.0),
    )  # fmt: skip
    assert result.status == "completed" and result.t.size == 21


@pytest.mark.parametrize("max_duration", [1e308, 2.0 + 1e-12])
def test_a_huge_max_duration_changes_nothing(max_duration: float) -> None:
    """1e308 s over 0.1-s samples is more samples than a float counts (found by the CLI fuzzer:
    an OverflowError out of tdid run before the run began); it allows the whole run."""
    plant = plant_from_spec("fopdt")
    plant.open(0.1)
    result = run_experiment(
        plant, experiment_from_spec("step"), duration=2.0, sample_period=0.1,
        safety=SafetyLimits(max_duration=max_duration),
    )  # fmt: skip
    assert result.status == "completed" and result.t.size == 21


# -- watchdog declarations ----------------------------------------------------------------------
def test_which_plants_warn_that_nothing_guards_them() -> None:
    assert unguarded_warning(plant_from_spec("pt326").info) is None  # simulated
    dcon = plant_from_spec("pt326-dcon:port=/nonexistent,watchdog=0.7")
    assert watchdog_of(dcon.info) == {"kind": "hardware", "timeout": 0.7}
    assert unguarded_warning(dcon.info) is None
    tclab = plant_from_spec("tclab:port=/nonexistent")
    warning = unguarded_warning(tclab.info)
    assert warning is not None and "no hardware or guardian watchdog" in warning


# -- the same through the emulators -------------------------------------------------------------
def stalled_dcon_run(
    tmp_path: Path, profile: str, spec_extra: str, experiment: str, stall: float
) -> tuple[Any, list[tuple[str, str, str]], float]:
    """A run on the DCON emulator whose host stalls ``stall`` s after sample 5: the clock
    jumps and the module's watchdog is tripped (the silence would have tripped it)."""
    with dcon_emulator(tmp_path / "bus", profile=profile) as emulator:
        plant = dcon_plant(
            parse_spec(f"pt326-dcon:port={emulator.link},profile={profile}{spec_extra}")
        )
        plant.open(0.05)
        clock = JumpClock()
        seen: list[float] = []

        def stall_after_five(t: float, r: float, u: float, y: float) -> None:
            seen.append(t)
            if len(seen) == 5:
                emulator.trip_watchdog()
                clock.offset += stall

        session = Session.create(tmp_path / "s.tdid")
        recorder = session.recorder()
        try:
            result = run_experiment(
                plant, experiment_from_spec(experiment), duration=2.0, sample_period=0.05,
                clock=clock, sink=recorder, on_sample=stall_after_five,
            )  # fmt: skip
        finally:
            plant.close()
        heater = emulator.heater_input
        events = session.events(recorder.experiment_id)
        session.close()
    return result, events, heater


def test_adam_watchdog_trip_during_a_stall_fails_the_run(tmp_path: Path) -> None:
    """ADAM-4024 accepts writes again after its watchdog tripped: only the time tells."""
    result, events, heater = stalled_dcon_run(
        tmp_path, "adam", "", "step:amplitude=4,start=0", stall=4.0
    )
    assert result.status == "failed", result.reason
    assert "watchdog" in (result.reason or "")
    assert result.t.size == 5 and np.all(result.u == 4.0)
    assert any(kind == "watchdog" for _, kind, _ in events) and heater == 0.0


def test_icp_trip_at_u0_is_not_cleared_as_idle(tmp_path: Path) -> None:
    result, events, heater = stalled_dcon_run(
        tmp_path, "dcon", ",u0=3", "step:amplitude=1,start=1.5", stall=3.0
    )
    assert result.status == "failed", result.reason
    assert result.t.size == 5 and np.all(result.u == 3.0)
    assert any(kind == "watchdog" for _, kind, _ in events) and heater == 0.0


def test_tclab_stall_leaves_a_gap_not_a_burst(tmp_path: Path) -> None:
    """No watchdog on a TCLab: the input held through the stall is what was recorded, so the
    run goes on, with a gap where it stalled and every stamp the time the sample was taken."""
    with TCLabEmulator(tmp_path / "tc", boot_time=0.05) as emulator:
        plant = plant_from_spec(f"tclab:port={emulator.link},boot_wait=0.3")
        plant.open(0.1)
        clock = JumpClock()
        seen: list[float] = []

        def stall(t: float, r: float, u: float, y: float) -> None:
            seen.append(t)
            if len(seen) == 3:
                clock.offset += 7.0

        sink = EventSink()
        try:
            result = run_experiment(
                plant, experiment_from_spec("step:amplitude=4,start=0"), duration=8.0,
                sample_period=0.1, clock=clock, sink=sink, on_sample=stall,
            )  # fmt: skip
        finally:
            plant.close()
    assert result.status == "completed", result.reason
    assert [kind for kind, _ in sink.events if kind == "stall"] == ["stall"]
    # 3 samples, a 7-s gap, then the rest on time: 81 deadlines less the ~70 missed.
    assert result.t[3] >= 7.2 and result.t.size <= 81 - 69
    assert np.all(result.lateness <= result.meta["max_lateness"])  # type: ignore[operator]


def test_cli_max_duration_trip_exits_1_with_its_reason(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from tdid_tui.cli import main

    code = main(["run", "--plant", "fopdt", "--experiment", "step", "--duration", "10",
                 "--dt", "0.1", "--max-duration", "2", "--fast",
                 "--session", str(tmp_path / "s.tdid")])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert err == ["tdid: run aborted: the run reached its maximum duration 2 s before the 10 s "
                   "asked for"]  # fmt: skip
    with Session.open(tmp_path / "s.tdid") as session:
        record = session.experiments()[0]
    assert record.status == "aborted" and record.samples == 21
