"""The experiment runner: drives any plant at a fixed sample period and records every sample.

Pacing is deadline based: sample k is due at t0 + k·h on the clock's monotonic scale, so an
overrun on one sample does not shift the ones after it (no drift). With a
:class:`~engine.plant.SimulatedClock` the run goes as fast as the plant computes.

Safety: every input is clamped to the plant's limits and to the tighter :class:`SafetyLimits`;
a trip, an abort or any exception ends the run with the plant input at its safe value
(``PlantInfo.safe_input``, heater off) before the runner returns or raises; a completed run
returns it to its initial value. The sink is told why the run ended. Rate-of-rise trip,
readiness gate and fault reporting: :mod:`engine.safety`.

Run hooks (optional, for plants with state of their own such as a loop on a plant controller): a
plant's ``prepare_run(experiment) -> dict`` is called before anything else (the dict joins the
run's metadata) and its ``finish_run(status) -> str`` after the last input write on every way
out; the sentence it returns (what it restored and read back) is recorded as a ``restored``
event and in ``meta["restored"]``, a failure as ``restore-failed``.

Stalls (real plants): a sample stamped ``k·h`` must have been taken within ``max_lateness``
seconds of that time. When tdid stalls (a stopped process, a swapped-out machine, a long
reconnect) the deadlines it missed are not made up in a burst under invented time stamps:
they are skipped, the record has a gap, and a ``stall`` event says where. If the stall outlasted
the plant's watchdog (``PlantInfo.extra["watchdog"]``: a module or guardian that drops the
input to its safe value when the host goes quiet) while the input was not already the safe one,
the plant no longer got the recorded input: the run ends ``failed``. A simulated plant has no
stalls: its time is the sample count.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from engine.errors import DeviceError, LinkLostError, TdidValueError
from engine.experiments import Experiment, ExperimentContext
from engine.plant import Clock, Plant, PlantInfo, SampleSink, ScaledClock, SimulatedClock
from engine.plant_state import (
    InputState,
    attach_input_state,
    leave_plant,
)
from engine.plant_state import watchdog_of as watchdog_of  # re-exported: callers import it here
from engine.safety import (
    OverrunMonitor,
    RateOfRiseMonitor,
    fault_counts,
    fault_increase,
    fault_summary,
    observe_readiness,
    plant_safety_defaults,
)
from engine.safety import SafetyLimits as SafetyLimits  # re-exported: callers import it here

FloatArray = NDArray[np.float64]


def unguarded_warning(info: PlantInfo) -> str | None:
    """The operator's warning before a run on a real plant without a watchdog (None: guarded or
    simulated): nothing but tdid itself turns the input off, so a killed or hung tdid leaves it."""
    if info.simulated or watchdog_of(info) is not None:
        return None
    return (
        f"warning: {info.name} has no hardware or guardian watchdog: if tdid is killed or hangs "
        f"the input stays where it was; stay with the plant"
    )


@dataclass
class RunResult:
    """What a run recorded and how it ended.

    Attributes:
        t: sample times, seconds from the start.
        r: setpoint (NaN for open-loop experiments).
        u: plant input applied at each sample.
        y: measured plant output at each sample.
        sample_period: h in seconds.
        status: ``completed``, ``aborted`` or ``failed``.
        reason: why it stopped early, or None.
        lateness: actual minus scheduled time of each sample, seconds (real-time runs).
        initial_input: the plant input before the run, restored at the end.
        input_state: what was confirmed about the plant input once the run let go of it
            (:class:`~engine.plant_state.InputState`); None only for a result built from a
            stored record.
    """

    t: FloatArray
    r: FloatArray
    u: FloatArray
    y: FloatArray
    sample_period: float
    status: str
    reason: str | None
    lateness: FloatArray
    initial_input: float
    meta: dict[str, object] = field(default_factory=dict)
    input_state: InputState | None = None

    @property
    def completed(self) -> bool:
        return self.status == "completed"


SampleCallback = Callable[[float, float, float, float], None]


def run_experiment(
    plant: Plant,
    experiment: Experiment,
    *,
    duration: float,
    sample_period: float,
    clock: Clock | None = None,
    sink: SampleSink | None = None,
    cancel: threading.Event | None = None,
    safety: SafetyLimits | None = None,
    on_sample: SampleCallback | None = None,
    keep_samples: bool = True,
) -> RunResult:
    """Run ``experiment`` on an already opened ``plant``.

    Args:
        plant: the plant, opened at ``sample_period``.
        experiment: the experiment (its ``begin`` is called here).
        duration: seconds; samples are taken at 0, h, 2h, ... up to and including ``duration``.
        sample_period: h in seconds.
        clock: time source; default a simulated clock for simulated plants, else real time.
        sink: where samples are recorded as they are taken.
        cancel: set it (from any thread) to abort; the input is restored within one sample.
        safety: extra limits and trips.
        on_sample: called after each sample with (t, r, u, y), e.g. to feed a live plot.
        keep_samples: False to keep no samples in memory (the result's arrays are then empty):
            a run recorded by ``sink`` alone needs memory independent of its length.

    Returns:
        The recorded run. Aborts and trips return normally with ``status="aborted"``.

    Raises:
        TdidValueError: bad duration or sample period, or a :class:`ScaledClock` (a speed
            factor) on a real plant.
        DeviceError: the plant failed; the sink records ``failed`` and the samples up to then.
    """
    if not (math.isfinite(sample_period) and sample_period > 0.0):
        raise TdidValueError(f"sample period must be > 0 s, got {sample_period}")
    if not (math.isfinite(duration) and duration > 0.0):
        raise TdidValueError(f"duration must be > 0 s, got {duration}")
    # A plant with a run hook (a loop on a plant controller) saves its pre-test state and sets
    # itself up for the experiment first; its info (operating input) may change by it.
    prepare = getattr(plant, "prepare_run", None)
    plant_meta = prepare(experiment) if callable(prepare) else None
    info = plant.info
    if isinstance(clock, ScaledClock) and not info.simulated:
        # A real plant's time is the wall clock: a speed factor would stamp its samples wrongly.
        raise TdidValueError(
            f"{info.name} is a real plant: it runs in real time, never at a speed factor"
        )
    # An experiment that needs something of the plant (a setpoint step needs the plant's own
    # controller, attached by prepare_run) refuses here, before the sink records a run.
    check_ready = getattr(experiment, "check_ready", None)
    if callable(check_ready):
        check_ready()
    # Without explicit limits, the ones the driver recommends (a TCLab's temperature trip).
    safety = safety or SafetyLimits(**plant_safety_defaults(info))  # type: ignore[arg-type]
    safety.validate(info)  # before any write: limits that exclude the rest input are refused
    if clock is None:
        from engine.plant import MonotonicClock

        clock = SimulatedClock() if info.simulated else MonotonicClock()
    cancel = cancel or threading.Event()
    input_min = max(info.input_min, safety.input_min if safety.input_min is not None else -math.inf)
    input_max = min(info.input_max, safety.input_max if safety.input_max is not None else math.inf)
    initial_input = info.clamp_input(info.operating_input)
    safe_input = info.clamp_input(info.safe_input)
    overrun = OverrunMonitor(sample_period)
    rise = (
        RateOfRiseMonitor(safety.max_output_rate, safety.rate_window)
        if safety.max_output_rate is not None
        else None
    )
    count = math.floor(duration / sample_period + 1e-9) + 1
    # A longer run than --max-duration allows is cut by a trip at the last allowed sample.
    allowed = count
    # compared as floats first: 1e308 s over a sample period is more samples than a float
    # holds (inf), and such a limit allows the whole run
    if safety.max_duration is not None and safety.max_duration / sample_period < count:
        allowed = min(count, math.floor(safety.max_duration / sample_period + 1e-9) + 1)
    max_lateness = (
        safety.max_lateness if safety.max_lateness is not None else 2.0 * sample_period + 0.25
    )
    watchdog = watchdog_of(info)
    stalls = _StallTracker(
        sample_period=sample_period,
        max_lateness=max_lateness,
        watchdog=None if watchdog is None else watchdog["timeout"],
        safe_input=safe_input,
        unit=info.input_unit,
    )

    times: list[float] = []
    setpoints: list[float] = []
    inputs: list[float] = []
    outputs: list[float] = []
    lateness: list[float] = []
    status, reason = "completed", None
    previous_input = initial_input
    meta: dict[str, object] = {
        "experiment": experiment.spec_text,
        "experiment_kind": experiment.kind,
        "plant": info.spec,
        "driver": info.driver,
        "sample_period": sample_period,
        "duration": duration,
        "initial_input": initial_input,
        **(plant_meta or {}),
    }
    if not info.simulated:
        meta["max_lateness"] = max_lateness
        meta["watchdog"] = watchdog
    if sink is not None:
        sink.begin(meta)
    faults_before = fault_counts(plant)  # a console keeps the link (and its counters) open
    failure: BaseException | None = None
    restore_error: BaseException | None = None
    try:
        if safety.readiness is not None:
            report = observe_readiness(
                plant,
                safety.readiness,
                sample_period=sample_period,
                hold_input=initial_input,
                clock=clock,
                cancel=cancel,
            )
            if report is None:
                status, reason = "aborted", "aborted by the operator"
                count = 0
            else:
                meta["readiness"] = report.as_dict()
                _event(sink, "readiness", report.reason or "the plant is at rest: ready")
                if not report.ready:
                    status, reason = "aborted", f"not ready: {report.reason}"
                    count = 0
        start = clock.now()
        began = False
        k = 0
        while k < min(count, allowed):
            scheduled = start + k * sample_period
            clock.sleep_until(scheduled, cancel)
            if cancel.is_set():
                status, reason = "aborted", "aborted by the operator"
                break
            late = clock.now() - scheduled
            if not info.simulated:
                fault = stalls.before_read(clock.now(), previous_input)
                if fault is not None:
                    status, reason = "failed", fault
                    _event(sink, "watchdog", fault)
                    break
            t = k * sample_period
            y = plant.read()
            overrun_trip = overrun.update(late)
            if not info.simulated and overrun_trip is None:
                verdict = stalls.after_read(clock.now() - scheduled, k, clock.now() - start)
                if verdict is not None:
                    kind, text, resume = verdict
                    _event(sink, kind, text)
                    if kind == "too-slow":
                        status, reason = "aborted", text
                        break
                    k = resume
                    continue
            if not began:
                began = True
                experiment.begin(
                    ExperimentContext(
                        operating_input=initial_input,
                        initial_output=y,
                        sample_period=sample_period,
                        input_min=input_min,
                        input_max=input_max,
                    )
                )
            if keep_samples:
                lateness.append(late)
            trip = _check_trips(y, safety) or overrun_trip
            if trip is None and rise is not None:
                trip = rise.update(t, y)
            if trip is None and k == allowed - 1 and allowed < count:
                trip = (
                    f"the run reached its maximum duration {safety.max_duration:g} s before the "
                    f"{duration:g} s asked for"
                )
            r, wanted = experiment.input_at(t, y)
            u = min(max(wanted, input_min), input_max) if math.isfinite(wanted) else initial_input
            if safety.max_input_rate is not None:
                step = safety.max_input_rate * sample_period
                u = min(max(u, previous_input - step), previous_input + step)
            if trip is not None:
                u = safe_input
            write_started = clock.now()
            plant.write(u)
            if not info.simulated:
                fault = stalls.after_write(write_started, clock.now(), previous_input)
                if fault is not None:
                    # The write went through, but the gap before it outlasted the watchdog.
                    status, reason = "failed", fault
                    _event(sink, "watchdog", fault)
                    break
            experiment.applied(u)
            previous_input = u
            if keep_samples:
                times.append(t)
                setpoints.append(r)
                inputs.append(u)
                outputs.append(y)
            if sink is not None:
                sink.record(t, r, u, y)
            if on_sample is not None:
                on_sample(t, r, u, y)
            if trip is not None:
                status, reason = "aborted", trip
                break
            k += 1
    except BaseException as error:  # restore the plant first, whatever happened
        failure = error
        status = "failed"
        reason = (
            f"{type(error).__name__}: {error}" if isinstance(error, DeviceError) else repr(error)
        )
        if isinstance(error, KeyboardInterrupt):
            status, reason = "aborted", "interrupted"
    finally:
        # What is known about the input afterwards is a fact, not an intention: written and
        # read back, written, refused, or unknown because the link is gone.
        input_state = leave_plant(plant, initial_input if status == "completed" else safe_input)
        if not input_state.known:
            restore_error = DeviceError(input_state.error or input_state.outcome)
        finish = getattr(plant, "finish_run", None)
        if callable(finish):  # the plant's own restore (mode, setpoint), confirmed by read-back
            try:
                restored = str(finish(status))
                meta["restored"] = restored
                _event(sink, "restored", restored)
                input_state = replace(input_state, restored=restored)
            except Exception as error:
                restore_error = restore_error or error
                meta["restore_failed"] = str(error)
                _event(sink, "restore-failed", str(error))
                # The plant's message says what guards it now (its watchdog logic, or nothing).
                input_state = replace(
                    input_state,
                    outcome="link-lost" if isinstance(error, LinkLostError) else "write-failed",
                    error=str(error),
                    protection="",
                )
        meta["input_state"] = input_state.as_dict()
        if not info.simulated:  # a real plant's record says what was confirmed at its end
            _event(sink, "input-state", input_state.sentence())
        if stalls.stalls:
            meta["stalls"] = list(stalls.stalls)
        faults = fault_increase(faults_before, fault_counts(plant))
        if faults:
            meta["device_faults"] = faults
            summary = fault_summary(faults)
            if summary is not None:
                _event(sink, "device-faults", summary)
        if sink is not None:
            sink.end(status, reason)
    if failure is not None:
        attach_input_state(failure, input_state)
        raise failure
    if restore_error is not None and status == "completed":
        unrestored = DeviceError(f"could not restore the plant input: {restore_error}")
        attach_input_state(unrestored, input_state)
        raise unrestored
    return RunResult(
        t=np.asarray(times, dtype=float),
        r=np.asarray(setpoints, dtype=float),
        u=np.asarray(inputs, dtype=float),
        y=np.asarray(outputs, dtype=float),
        sample_period=sample_period,
        status=status,
        reason=reason,
        lateness=np.asarray(lateness, dtype=float),
        initial_input=initial_input,
        meta=meta,
        input_state=input_state,
    )


class _StallTracker:
    """Tells a stall (tdid itself stopped) from a device too slow, and a watchdog trip from both.

    Args:
        sample_period: h, s.
        max_lateness: a sample later than this is not recorded under its scheduled time.
        watchdog: the plant's watchdog timeout, s (None: it has none).
        safe_input: the input the watchdog puts the plant at.
        unit: the input's unit, for messages.
    """

    #: A second stall fewer than this many samples after the last one is a slow device.
    REPEAT = 10

    def __init__(
        self,
        *,
        sample_period: float,
        max_lateness: float,
        watchdog: float | None,
        safe_input: float,
        unit: str,
    ) -> None:
        self.h = sample_period
        self.max_lateness = max_lateness
        self.watchdog = watchdog
        self.safe_input = safe_input
        self.unit = unit
        self.stalls: list[dict[str, float]] = []
        # When the last write was sent: the device re-armed its watchdog on receiving it, at
        # some moment before the reply came back, so a gap counted from the send is never
        # shorter than the one the device saw.
        self._last_write: float | None = None
        self._previous_late = 0.0
        self._last_resume: int | None = None

    def _watchdog_fault(self, now: float, held: float) -> str | None:
        if self.watchdog is None or self._last_write is None:
            return None
        quiet = now - self._last_write
        if quiet <= self.watchdog or held == self.safe_input:
            # Within the timeout, or the watchdog put the input where it already was.
            return None
        return (
            f"tdid was stalled {quiet:.3g} s since its last write was sent, longer than the "
            f"plant's watchdog ({self.watchdog:g} s): the watchdog may have put the input at "
            f"{self.safe_input:g} {self.unit} while {held:g} {self.unit} was recorded, so the "
            "record stops here"
        )

    def before_read(self, now: float, held: float) -> str | None:
        """Before sampling: a watchdog that must have tripped since the last write (else None)."""
        return self._watchdog_fault(now, held)

    def after_write(self, started: float, now: float, held: float) -> str | None:
        """After a write sent at ``started``: a stall during this sample's I/O that outlasted
        the watchdog (the gap counted from the last write's send to this reply, the longest
        the device can have been without a write)."""
        fault = self._watchdog_fault(now, held)
        self._last_write = started
        return fault

    def after_read(
        self, late: float, k: int, elapsed: float
    ) -> tuple[str, str, int] | None:
        """Judge a sample ``late`` s after its deadline once its output is read.

        Returns:
            None when it may be recorded as sample ``k``; else (event kind, message, next
            sample index): ``stall`` (skip to the next deadline) or ``too-slow`` (trip).
        """
        previous, self._previous_late = self._previous_late, late
        if late <= self.max_lateness:
            return None
        if previous > 0.5 * self.max_lateness:
            # The lateness was building up: the device cannot keep up, not a one-off stall.
            return (
                "too-slow",
                f"the device is too slow for the sample period {self.h:g} s: a sample ran "
                f"{late:.3g} s late after one {previous:.3g} s late; use a larger --dt",
                k,
            )
        if self._last_resume is not None and k - self._last_resume < self.REPEAT:
            # Stalls one after another: skipping ahead hides a device that cannot keep up.
            return (
                "too-slow",
                f"the device is too slow for the sample period {self.h:g} s: samples ran "
                f"{late:.3g} s late again {k - self._last_resume} samples after the last "
                "stall; use a larger --dt",
                k,
            )
        resume = max(k + 1, math.ceil(elapsed / self.h - 1e-9))
        self._last_resume = resume
        self.stalls.append({"t": k * self.h, "late": late, "missed": float(resume - k)})
        self._previous_late = 0.0
        return (
            "stall",
            f"tdid stalled: the sample due at t = {k * self.h:.6g} s came {late:.3g} s late "
            f"(bound {self.max_lateness:.3g} s); {resume - k} samples up to t = "
            f"{resume * self.h:.6g} s were not taken, so the record has a gap there",
            resume,
        )


def _event(sink: SampleSink | None, kind: str, message: str) -> None:
    """Record an event when the sink keeps events (a session recorder); else nothing."""
    record = getattr(sink, "event", None)
    if callable(record):
        record(kind, message)


def _check_trips(y: float, safety: SafetyLimits) -> str | None:
    if not math.isfinite(y):
        return f"the plant output is not a number ({y})"
    if safety.output_high is not None and y > safety.output_high:
        return f"output {y:.4g} above the high trip {safety.output_high:.4g}"
    if safety.output_low is not None and y < safety.output_low:
        return f"output {y:.4g} below the low trip {safety.output_low:.4g}"
    return None
