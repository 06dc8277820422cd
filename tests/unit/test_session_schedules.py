"""Gain schedules in session files (sessions/store.py, schema version 2), and old files.

Reference values are the ones written: a stored schedule must read back exactly (JSON round
trip of floats is exact), with its points linked to their experiments and models; a version-1
file (written before schedules existed: the same tables without ``schedules`` and
``schedule_points``) must open unchanged, read as holding no schedule, and be upgraded in
place only when a schedule is first written to it.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from sessions import Session, SessionError
from sessions.store import SCHEMA, SCHEMA_VERSION

ENTRY = {
    "input_level": 20.0,
    "step": 5.0,
    "output_level": 3.1,
    "output_after": 3.2,
    "K": 0.021,
    "tau": 2.8,
    "d": 1.54,
    "ratio": 0.55,
    "fit_percent": 97.5,
    "warnings": [],
    "model": {"structure": "fopdt", "K": 0.021, "tau": 2.8, "d": 1.54},
}


def _experiment(session: Session) -> int:
    recorder = session.recorder()
    recorder.begin({"experiment": "step:amplitude=5.0,start=7.5", "experiment_kind": "step"})
    for k in range(3):
        recorder.record(0.05 * k, float("nan"), 20.0, 3.1)
    recorder.end("completed", None)
    assert recorder.experiment_id is not None
    return recorder.experiment_id


def test_a_schedule_reads_back_with_its_points_linked(tmp_path: Path) -> None:
    with Session.create(tmp_path / "s.tdid") as session:
        plan = {"levels": [50.0, 20.0], "step": 5.0, "settle": 30.0, "record": 30.0}
        schedule_id = session.start_schedule("two-point", "ph:seed=1", plan)
        assert session.schedule(schedule_id).status == "running"
        approach, window = _experiment(session), _experiment(session)
        model_id = session.save_model(window, "two-point", {"model": ENTRY["model"]})
        tuning = {"rule": "simc-pi", "Kc": 42.3, "Ti": 2.8, "Td": 0.0}
        session.add_schedule_point(
            schedule_id,
            input_level=50.0,
            step=5.0,
            experiment_id=window,
            approach_experiment_id=approach,
            model_id=model_id,
            entry={**ENTRY, "input_level": 50.0},
            tuning=tuning,
        )
        session.add_schedule_point(schedule_id, input_level=20.0, step=5.0, entry=ENTRY)
        session.add_schedule_point(schedule_id, input_level=80.0, step=5.0, failure="no response")
        session.finish_schedule(schedule_id, "completed")
    with Session.open(tmp_path / "s.tdid") as session:
        (stored,) = session.schedules()
        assert stored.id == schedule_id and stored.method == "two-point"
        assert stored.plant_spec == "ph:seed=1" and stored.plan == plan
        assert stored.status == "completed" and stored.stopped_at is not None
        assert [p.input_level for p in stored.points] == [50.0, 20.0, 80.0]  # as run
        assert [p.input_level for p in stored.entries] == [20.0, 50.0]  # by level
        first = stored.points[0]
        assert (first.experiment_id, first.approach_experiment_id) == (window, approach)
        assert first.model_id == model_id and first.tuning == tuning
        assert first.entry == {**ENTRY, "input_level": 50.0}
        (failed,) = stored.failures
        assert failed.failure == "no response" and failed.entry is None
        assert session.models(window)[0].id == model_id


def test_bad_points_and_unknown_schedules_are_refused(tmp_path: Path) -> None:
    with Session.create(tmp_path / "s.tdid") as session:
        schedule_id = session.start_schedule("two-point", "ph", {})
        with pytest.raises(SessionError, match="either a model entry or a failure"):
            session.add_schedule_point(schedule_id, input_level=1.0, step=1.0)
        with pytest.raises(SessionError, match="either a model entry or a failure"):
            session.add_schedule_point(
                schedule_id, input_level=1.0, step=1.0, entry=ENTRY, failure="x"
            )
        with pytest.raises(SessionError, match="cannot record the schedule point"):
            session.add_schedule_point(schedule_id + 1, input_level=1.0, step=1.0, failure="x")
        with pytest.raises(SessionError, match="no gain schedule 7"):
            session.schedule(7)
        assert session.schedule(schedule_id).points == []


def _version_one_file(path: Path) -> None:
    """A session file as version 1 wrote it: every table but the two of version 2."""
    version_one = SCHEMA.split("CREATE TABLE IF NOT EXISTS schedules")[0]
    connection = sqlite3.connect(path)
    connection.executescript(version_one)
    connection.executemany(
        "INSERT INTO meta(key, value) VALUES (?, ?)",
        [("format", "tdid-session"), ("schema_version", "1"), ("created_at", "2026-01-01")],
    )
    connection.execute(
        "INSERT INTO experiments(kind, spec, plant_spec, driver, software_version,"
        " sample_period, started_at, status) VALUES ('step', 'step:amplitude=1', 'pt326',"
        " 'simulated', '0.1', 0.1, '2026-01-01', 'completed')"
    )
    connection.executemany(
        "INSERT INTO samples(experiment_id, k, t, r, u, y) VALUES (1, ?, ?, NULL, 0.0, ?)",
        [(k, 0.1 * k, 0.5 * k) for k in range(4)],
    )
    connection.commit()
    connection.close()


def _tables(path: Path) -> set[str]:
    connection = sqlite3.connect(path)
    try:
        return {r[0] for r in connection.execute("SELECT name FROM sqlite_master")}
    finally:
        connection.close()


def test_a_version_one_file_opens_and_is_upgraded_only_by_a_first_schedule(
    tmp_path: Path,
) -> None:
    path = tmp_path / "old.tdid"
    _version_one_file(path)
    assert SCHEMA_VERSION == 2
    with Session.open(path) as session:
        assert session.schedules() == []
        assert [r.spec for r in session.experiments()] == ["step:amplitude=1"]
        assert list(session.samples(1).y) == [0.0, 0.5, 1.0, 1.5]
        assert session.meta()["schema_version"] == "1"
    # Reading it (a report, the browser) leaves it a version-1 file.
    assert "schedules" not in _tables(path)
    with Session.open(path) as session:
        schedule_id = session.start_schedule("two-point", "pt326", {"levels": [1.0]})
        session.add_schedule_point(schedule_id, input_level=1.0, step=1.0, failure="x")
        assert session.meta()["schema_version"] == str(SCHEMA_VERSION)
    assert {"schedules", "schedule_points"} <= _tables(path)
    with Session.open(path) as session:
        assert [s.id for s in session.schedules()] == [schedule_id]
        assert session.experiment(1).samples == 4


def test_a_new_file_is_version_two_and_a_newer_one_is_refused(tmp_path: Path) -> None:
    with Session.create(tmp_path / "new.tdid") as session:
        assert session.meta()["schema_version"] == "2"
        assert session.schedules() == []
    connection = sqlite3.connect(tmp_path / "new.tdid")
    connection.execute("UPDATE meta SET value = '3' WHERE key = 'schema_version'")
    connection.commit()
    connection.close()
    with pytest.raises(SessionError, match="newer tdid"):
        Session.open(tmp_path / "new.tdid")
