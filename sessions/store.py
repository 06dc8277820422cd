"""Session files: one SQLite database (stdlib sqlite3, WAL journal) per commissioning session.

A session records each experiment's spec, the plant spec and driver, the software version, start
and stop times, every sample, the models identified from it and the tuning chosen. Samples are
committed at least once per second while a run goes on (and at its end), so a process killed with
SIGKILL loses at most the last second of samples and the file opens cleanly afterwards: SQLite's
WAL journal makes every committed transaction survive the death of the writing process.

Opening a file that is not a tdid session (or is damaged) raises :class:`SessionError` with a
one-line message, never a raw ``sqlite3`` exception.

Schema versions: 1 has experiments, samples, models, tunings and events; 2 adds ``schedules`` and
``schedule_points``. A version-1 file opens as it is (it reads as holding no schedule) and is
upgraded in place, by creating the two tables, only when a schedule is first written to it; a
file of a newer version than this code knows is refused.
"""

from __future__ import annotations

import json
import math
import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from engine.errors import TdidValueError

FloatArray = NDArray[np.float64]

FORMAT_NAME = "tdid-session"
SCHEMA_VERSION = 2
#: Longest time samples may wait in memory before they are committed, seconds.
COMMIT_INTERVAL = 0.5

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS experiments (
    id INTEGER PRIMARY KEY,
    kind TEXT NOT NULL,
    spec TEXT NOT NULL,
    plant_spec TEXT NOT NULL,
    driver TEXT NOT NULL,
    software_version TEXT NOT NULL,
    sample_period REAL NOT NULL,
    duration REAL,
    initial_input REAL,
    started_at TEXT NOT NULL,
    stopped_at TEXT,
    status TEXT NOT NULL DEFAULT 'running',
    reason TEXT,
    meta_json TEXT NOT NULL DEFAULT '{}'
);
CREATE TABLE IF NOT EXISTS samples (
    experiment_id INTEGER NOT NULL REFERENCES experiments(id),
    k INTEGER NOT NULL,
    t REAL NOT NULL,
    r REAL,
    u REAL NOT NULL,
    y REAL NOT NULL,
    PRIMARY KEY (experiment_id, k)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS models (
    id INTEGER PRIMARY KEY,
    experiment_id INTEGER REFERENCES experiments(id),
    method TEXT NOT NULL,
    created_at TEXT NOT NULL,
    result_json TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS tunings (
    id INTEGER PRIMARY KEY,
    model_id INTEGER REFERENCES models(id),
    rule_id TEXT NOT NULL,
    settings_json TEXT NOT NULL,
    chosen_at TEXT NOT NULL,
    note TEXT
);
CREATE TABLE IF NOT EXISTS events (
    id INTEGER PRIMARY KEY,
    experiment_id INTEGER REFERENCES experiments(id),
    at TEXT NOT NULL,
    kind TEXT NOT NULL,
    message TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS schedules (
    id INTEGER PRIMARY KEY,
    method TEXT NOT NULL,
    plant_spec TEXT NOT NULL,
    plan_json TEXT NOT NULL DEFAULT '{}',
    started_at TEXT NOT NULL,
    stopped_at TEXT,
    status TEXT NOT NULL DEFAULT 'running'
);
CREATE TABLE IF NOT EXISTS schedule_points (
    id INTEGER PRIMARY KEY,
    schedule_id INTEGER NOT NULL REFERENCES schedules(id),
    input_level REAL NOT NULL,
    step REAL NOT NULL,
    experiment_id INTEGER REFERENCES experiments(id),
    approach_experiment_id INTEGER REFERENCES experiments(id),
    model_id INTEGER REFERENCES models(id),
    entry_json TEXT,
    failure TEXT,
    tuning_json TEXT
);
"""
#: The tables schema version 2 added (created in a version-1 file at its first schedule).
SCHEDULE_TABLES = ("schedules", "schedule_points")


class SessionError(TdidValueError):
    """A session file cannot be created, opened or read (foreign, damaged, missing)."""


def software_version() -> str:
    """The installed tdid version (``unknown`` when running from a bare checkout)."""
    from importlib import metadata

    try:
        return metadata.version("tdid")
    except metadata.PackageNotFoundError:
        return "unknown"


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def default_session_path(directory: Path | None = None) -> Path:
    """A new session file under the user's data directory (XDG), named by date and time."""
    if directory is None:
        import platformdirs

        directory = Path(platformdirs.user_data_dir("tdid")) / "sessions"
    stamp = datetime.now().strftime("%Y-%m-%d_%H%M%S")
    path = directory / f"{stamp}.tdid"
    counter = 1
    while path.exists():
        counter += 1
        path = directory / f"{stamp}_{counter}.tdid"
    return path


@dataclass(frozen=True)
class ExperimentRecord:
    """One experiment row of a session (no samples)."""

    id: int
    kind: str
    spec: str
    plant_spec: str
    driver: str
    software_version: str
    sample_period: float
    duration: float | None
    initial_input: float | None
    started_at: str
    stopped_at: str | None
    status: str
    reason: str | None
    samples: int
    meta: dict[str, Any]


@dataclass(frozen=True)
class StoredSamples:
    """The samples of one experiment: t, r (NaN when absent), u, y."""

    t: FloatArray
    r: FloatArray
    u: FloatArray
    y: FloatArray


@dataclass(frozen=True)
class ModelRecord:
    """An identified model stored in a session."""

    id: int
    experiment_id: int | None
    method: str
    created_at: str
    result: dict[str, Any]


@dataclass(frozen=True)
class TuningRecord:
    """A tuning chosen by the operator."""

    id: int
    model_id: int | None
    rule_id: str
    settings: dict[str, Any]
    chosen_at: str
    note: str | None


@dataclass(frozen=True)
class SchedulePointRecord:
    """One operating point of a stored gain schedule.

    Attributes:
        id: the point's row id.
        schedule_id: the schedule it belongs to.
        input_level: input the plant was held at before the step (input units).
        step: the signed input step (input units).
        experiment_id: the step window's experiment (the data the model came from), or None
            when the run stopped before the window.
        approach_experiment_id: the experiment of the move to the level, or None.
        model_id: the model identified there, or None when the method failed.
        entry: the local model's row (``engine.gain_schedule.ScheduleEntry.as_dict()``: K, tau,
            d, ratio, fit_percent, output_level, warnings, ...), or None when it failed.
        failure: why no model was identified there, or None.
        tuning: a controller tuning for this point, when one was chosen or computed.
    """

    id: int
    schedule_id: int
    input_level: float
    step: float
    experiment_id: int | None
    approach_experiment_id: int | None
    model_id: int | None
    entry: dict[str, Any] | None
    failure: str | None
    tuning: dict[str, Any] | None


@dataclass(frozen=True)
class ScheduleRecord:
    """A gain schedule stored in a session, with its operating points in the order run.

    Attributes:
        id: the schedule's row id.
        method: the identification method used at every point.
        plant_spec: the plant's spec.
        plan: what was asked (levels, step, settle, record, both directions, ...).
        started_at: when it started (ISO 8601, UTC).
        stopped_at: when it ended, or None when the process died while it ran.
        status: ``running`` (or interrupted), ``completed``, ``stopped`` or ``failed``.
        points: the operating points recorded so far.
    """

    id: int
    method: str
    plant_spec: str
    plan: dict[str, Any]
    started_at: str
    stopped_at: str | None
    status: str
    points: list[SchedulePointRecord]

    @property
    def entries(self) -> list[SchedulePointRecord]:
        """The points that gave a model, sorted by operating level then step (the table)."""
        return sorted(
            (point for point in self.points if point.entry is not None),
            key=lambda point: (point.input_level, point.step),
        )

    @property
    def failures(self) -> list[SchedulePointRecord]:
        """The points where no model was identified."""
        return [point for point in self.points if point.entry is None]


class Session:
    """An open session file. Use :meth:`create` or :meth:`open`; close with :meth:`close`."""

    def __init__(self, path: Path, connection: sqlite3.Connection) -> None:
        self.path = path
        self._connection = connection

    # -- opening ---------------------------------------------------------------------------
    @classmethod
    def create(cls, path: Path) -> Session:
        """Create a new, empty session file (parent directories too).

        Raises:
            SessionError: the file exists already or cannot be written.
        """
        path = Path(path)
        if path.exists() and path.stat().st_size > 0:
            raise SessionError(f"{path} exists already; give a new session file name")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            connection = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
            _configure(connection)
            with _transaction(connection):
                for statement in SCHEMA.split(";"):
                    if statement.strip():
                        connection.execute(statement)
                connection.executemany(
                    "INSERT INTO meta(key, value) VALUES (?, ?)",
                    [
                        ("format", FORMAT_NAME),
                        ("schema_version", str(SCHEMA_VERSION)),
                        ("created_at", _now()),
                        ("software_version", software_version()),
                    ],
                )
        except (sqlite3.Error, OSError) as error:
            raise SessionError(f"cannot create session file {path}: {error}") from None
        return cls(path, connection)

    @classmethod
    def open(cls, path: Path) -> Session:
        """Open an existing session file.

        Raises:
            SessionError: missing, not SQLite, not a tdid session, damaged, or a newer schema.
        """
        path = Path(path)
        if not path.is_file():
            raise SessionError(f"session file {path} does not exist")
        try:
            with path.open("rb") as handle:
                header = handle.read(16)
        except OSError as error:
            raise SessionError(f"cannot read {path}: {error.strerror}") from None
        if header != b"SQLite format 3\x00":
            raise SessionError(f"{path} is not a tdid session file (not an SQLite database)")
        try:
            connection = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
            tables = {
                row[0]
                for row in connection.execute("SELECT name FROM sqlite_master WHERE type='table'")
            }
            # Look before touching: a foreign database must not be switched to WAL by us.
            if "meta" not in tables or "experiments" not in tables:
                connection.close()
                raise SessionError(f"{path} is an SQLite file but not a tdid session")
            rows = dict(connection.execute("SELECT key, value FROM meta").fetchall())
            if rows.get("format") != FORMAT_NAME:
                connection.close()
                raise SessionError(f"{path} is an SQLite file but not a tdid session")
            _configure(connection)
            check = connection.execute("PRAGMA quick_check").fetchone()
        except sqlite3.Error as error:
            raise SessionError(f"{path} is not a readable tdid session file ({error})") from None
        if check is None or check[0] != "ok":
            connection.close()
            raise SessionError(
                f"{path} is damaged: {check[0] if check else 'integrity check failed'}"
            )
        version = int(rows.get("schema_version", "0"))
        if version > SCHEMA_VERSION:
            connection.close()
            raise SessionError(f"{path} was written by a newer tdid (schema {version})")
        return cls(path, connection)

    def close(self) -> None:
        """Close the file (idempotent)."""
        with suppress(sqlite3.Error):
            self._connection.close()

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- writing -----------------------------------------------------------------------------
    def recorder(self) -> SessionRecorder:
        """A :class:`~engine.plant.SampleSink` that records one run as a new experiment."""
        return SessionRecorder(self)

    def _insert_experiment(self, meta: dict[str, Any]) -> int:
        known = {"experiment", "experiment_kind", "plant", "driver", "sample_period", "duration"}
        extra = {k: v for k, v in meta.items() if k not in known}
        with _transaction(self._connection):
            cursor = self._connection.execute(
                "INSERT INTO experiments(kind, spec, plant_spec, driver, software_version,"
                " sample_period, duration, initial_input, started_at, meta_json)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    str(meta.get("experiment_kind", "data")),
                    str(meta.get("experiment", "data")),
                    str(meta.get("plant", "")),
                    str(meta.get("driver", "")),
                    software_version(),
                    float(meta.get("sample_period", 0.0)),
                    _optional_float(meta.get("duration")),
                    _optional_float(meta.get("initial_input")),
                    _now(),
                    json.dumps(extra, default=str),
                ),
            )
        assert cursor.lastrowid is not None
        return int(cursor.lastrowid)

    def _insert_samples(
        self, experiment_id: int, rows: list[tuple[int, float, float, float, float]]
    ) -> None:
        if not rows:
            return
        with _transaction(self._connection):
            self._connection.executemany(
                "INSERT INTO samples(experiment_id, k, t, r, u, y) VALUES (?, ?, ?, ?, ?, ?)",
                [(experiment_id, k, t, _nullable(r), u, y) for k, t, r, u, y in rows],
            )

    def _finish_experiment(self, experiment_id: int, status: str, reason: str | None) -> None:
        with _transaction(self._connection):
            self._connection.execute(
                "UPDATE experiments SET status = ?, reason = ?, stopped_at = ? WHERE id = ?",
                (status, reason, _now(), experiment_id),
            )

    def import_samples(
        self,
        *,
        kind: str,
        spec: str,
        plant_spec: str,
        samples: StoredSamples,
        sample_period: float,
        note: str = "imported",
    ) -> int:
        """Store data recorded elsewhere (an imported CSV) as a completed experiment."""
        experiment_id = self._insert_experiment(
            {
                "experiment_kind": kind,
                "experiment": spec,
                "plant": plant_spec,
                "driver": "import",
                "sample_period": sample_period,
                "duration": float(samples.t[-1] - samples.t[0]) if samples.t.size else 0.0,
                "note": note,
            }
        )
        rows = [
            (k, float(t), float(r), float(u), float(y))
            for k, (t, r, u, y) in enumerate(
                zip(samples.t, samples.r, samples.u, samples.y, strict=True)
            )
        ]
        self._insert_samples(experiment_id, rows)
        self._finish_experiment(experiment_id, "completed", None)
        return experiment_id

    def add_event(self, experiment_id: int | None, kind: str, message: str) -> None:
        """Record a trip, fault or operator note."""
        with _transaction(self._connection):
            self._connection.execute(
                "INSERT INTO events(experiment_id, at, kind, message) VALUES (?, ?, ?, ?)",
                (experiment_id, _now(), kind, message),
            )

    def save_model(self, experiment_id: int | None, method: str, result: dict[str, Any]) -> int:
        """Store an identified model (the ``IdentificationResult.as_dict()`` form)."""
        with _transaction(self._connection):
            cursor = self._connection.execute(
                "INSERT INTO models(experiment_id, method, created_at, result_json)"
                " VALUES (?, ?, ?, ?)",
                (experiment_id, method, _now(), json.dumps(result, default=_json_default)),
            )
        assert cursor.lastrowid is not None
        return int(cursor.lastrowid)

    def add_uncertainty(self, model_id: int, uncertainty: dict[str, Any]) -> None:
        """Attach the parameter uncertainty of a stored model (``Uncertainty.as_dict()``, from
        ``engine.identification.uncertainty``) to its result, under ``uncertainty``.

        Raises:
            SessionError: no model ``model_id`` in this session.
        """
        with _transaction(self._connection):
            row = self._connection.execute(
                "SELECT result_json FROM models WHERE id = ?", (model_id,)
            ).fetchone()
            if row is None:
                raise SessionError(f"no model {model_id} in {self.path}")
            result = json.loads(row[0])
            result["uncertainty"] = uncertainty
            self._connection.execute(
                "UPDATE models SET result_json = ? WHERE id = ?",
                (json.dumps(result, default=_json_default), model_id),
            )

    def save_tuning(
        self, model_id: int | None, rule_id: str, settings: dict[str, Any], note: str | None = None
    ) -> int:
        """Record the tuning the operator chose, and why (``note``)."""
        with _transaction(self._connection):
            cursor = self._connection.execute(
                "INSERT INTO tunings(model_id, rule_id, settings_json, chosen_at, note)"
                " VALUES (?, ?, ?, ?, ?)",
                (model_id, rule_id, json.dumps(settings, default=_json_default), _now(), note),
            )
        assert cursor.lastrowid is not None
        return int(cursor.lastrowid)

    def start_schedule(self, method: str, plant_spec: str, plan: dict[str, Any]) -> int:
        """Record that a gain schedule starts; its points follow with :meth:`add_schedule_point`.

        Args:
            method: identification method id used at every point.
            plant_spec: the plant's spec.
            plan: the request (levels, step, settle, record, ...), JSON-safe.

        Returns:
            The schedule's id.
        """
        self._ensure_schedule_tables()
        with _transaction(self._connection):
            cursor = self._connection.execute(
                "INSERT INTO schedules(method, plant_spec, plan_json, started_at)"
                " VALUES (?, ?, ?, ?)",
                (method, plant_spec, json.dumps(plan, default=_json_default), _now()),
            )
        assert cursor.lastrowid is not None
        return int(cursor.lastrowid)

    def add_schedule_point(
        self,
        schedule_id: int,
        *,
        input_level: float,
        step: float,
        experiment_id: int | None = None,
        approach_experiment_id: int | None = None,
        model_id: int | None = None,
        entry: dict[str, Any] | None = None,
        failure: str | None = None,
        tuning: dict[str, Any] | None = None,
    ) -> int:
        """Record one operating point of a schedule as soon as it is identified (or failed).

        Args:
            schedule_id: from :meth:`start_schedule`.
            input_level: the level (input units).
            step: the signed step (input units).
            experiment_id: the step window's experiment.
            approach_experiment_id: the experiment of the move to the level.
            model_id: the model saved with :meth:`save_model`.
            entry: the local model's row (``ScheduleEntry.as_dict()``); None when it failed.
            failure: why the point gave no model.
            tuning: a controller tuning for this point.

        Raises:
            SessionError: neither an entry nor a failure, or an unknown schedule.
        """
        if (entry is None) == (failure is None):
            raise SessionError("a schedule point has either a model entry or a failure")
        self._ensure_schedule_tables()
        try:
            with _transaction(self._connection):
                cursor = self._connection.execute(
                    "INSERT INTO schedule_points(schedule_id, input_level, step, experiment_id,"
                    " approach_experiment_id, model_id, entry_json, failure, tuning_json)"
                    " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        schedule_id,
                        float(input_level),
                        float(step),
                        experiment_id,
                        approach_experiment_id,
                        model_id,
                        None if entry is None else json.dumps(entry, default=_json_default),
                        failure,
                        None if tuning is None else json.dumps(tuning, default=_json_default),
                    ),
                )
        except sqlite3.IntegrityError as error:
            raise SessionError(f"cannot record the schedule point: {error}") from None
        assert cursor.lastrowid is not None
        return int(cursor.lastrowid)

    def finish_schedule(self, schedule_id: int, status: str) -> None:
        """Record how a schedule ended: ``completed``, ``stopped`` (operator) or ``failed``."""
        self._ensure_schedule_tables()
        with _transaction(self._connection):
            self._connection.execute(
                "UPDATE schedules SET status = ?, stopped_at = ? WHERE id = ?",
                (status, _now(), schedule_id),
            )

    def _ensure_schedule_tables(self) -> None:
        """Upgrade a version-1 file in place: create the schedule tables, raise the version."""
        if all(self._has_table(name) for name in SCHEDULE_TABLES):
            return
        with _transaction(self._connection):
            for statement in SCHEMA.split(";"):
                if statement.strip():
                    self._connection.execute(statement)
            self._connection.execute(
                "UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION),)
            )

    def _has_table(self, name: str) -> bool:
        rows = self._query("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?", (name,))
        return bool(rows)

    # -- reading -----------------------------------------------------------------------------
    def experiments(self) -> list[ExperimentRecord]:
        """All experiments, oldest first, with their sample counts."""
        rows = self._query(
            "SELECT e.id, kind, spec, plant_spec, driver, software_version, sample_period,"
            " duration, initial_input, started_at, stopped_at, status, reason, meta_json,"
            " (SELECT COUNT(*) FROM samples s WHERE s.experiment_id = e.id)"
            " FROM experiments e ORDER BY e.id"
        )
        return [
            ExperimentRecord(
                id=row[0],
                kind=row[1],
                spec=row[2],
                plant_spec=row[3],
                driver=row[4],
                software_version=row[5],
                sample_period=row[6],
                duration=row[7],
                initial_input=row[8],
                started_at=row[9],
                stopped_at=row[10],
                status=row[11],
                reason=row[12],
                meta=json.loads(row[13] or "{}"),
                samples=row[14],
            )
            for row in rows
        ]

    def experiment(self, experiment_id: int) -> ExperimentRecord:
        """One experiment's record.

        Raises:
            SessionError: no such experiment.
        """
        for record in self.experiments():
            if record.id == experiment_id:
                return record
        ids = ", ".join(str(r.id) for r in self.experiments()) or "none"
        raise SessionError(f"{self.path} has no experiment {experiment_id} (it has: {ids})")

    def samples(self, experiment_id: int) -> StoredSamples:
        """The samples of one experiment, in order."""
        self.experiment(experiment_id)
        rows = self._query(
            "SELECT t, r, u, y FROM samples WHERE experiment_id = ? ORDER BY k", (experiment_id,)
        )
        data = np.array(
            [[t, math.nan if r is None else r, u, y] for t, r, u, y in rows], dtype=float
        ).reshape(-1, 4)
        return StoredSamples(t=data[:, 0], r=data[:, 1], u=data[:, 2], y=data[:, 3])

    def models(self, experiment_id: int | None = None) -> list[ModelRecord]:
        """Stored models, optionally of one experiment."""
        sql = "SELECT id, experiment_id, method, created_at, result_json FROM models"
        params: tuple[Any, ...] = ()
        if experiment_id is not None:
            sql += " WHERE experiment_id = ?"
            params = (experiment_id,)
        return [
            ModelRecord(row[0], row[1], row[2], row[3], json.loads(row[4]))
            for row in self._query(sql + " ORDER BY id", params)
        ]

    def tunings(self) -> list[TuningRecord]:
        """Tunings chosen in this session."""
        rows = self._query(
            "SELECT id, model_id, rule_id, settings_json, chosen_at, note FROM tunings ORDER BY id"
        )
        return [TuningRecord(r[0], r[1], r[2], json.loads(r[3]), r[4], r[5]) for r in rows]

    def schedules(self) -> list[ScheduleRecord]:
        """Stored gain schedules, oldest first, each with its points (none in a version-1 file)."""
        if not all(self._has_table(name) for name in SCHEDULE_TABLES):
            return []
        points: dict[int, list[SchedulePointRecord]] = {}
        for row in self._query(
            "SELECT id, schedule_id, input_level, step, experiment_id, approach_experiment_id,"
            " model_id, entry_json, failure, tuning_json FROM schedule_points ORDER BY id"
        ):
            points.setdefault(row[1], []).append(
                SchedulePointRecord(
                    id=row[0],
                    schedule_id=row[1],
                    input_level=row[2],
                    step=row[3],
                    experiment_id=row[4],
                    approach_experiment_id=row[5],
                    model_id=row[6],
                    entry=None if row[7] is None else json.loads(row[7]),
                    failure=row[8],
                    tuning=None if row[9] is None else json.loads(row[9]),
                )
            )
        return [
            ScheduleRecord(
                id=row[0],
                method=row[1],
                plant_spec=row[2],
                plan=json.loads(row[3] or "{}"),
                started_at=row[4],
                stopped_at=row[5],
                status=row[6],
                points=points.get(row[0], []),
            )
            for row in self._query(
                "SELECT id, method, plant_spec, plan_json, started_at, stopped_at, status"
                " FROM schedules ORDER BY id"
            )
        ]

    def schedule(self, schedule_id: int) -> ScheduleRecord:
        """One stored gain schedule.

        Raises:
            SessionError: no such schedule.
        """
        stored = self.schedules()
        for record in stored:
            if record.id == schedule_id:
                return record
        ids = ", ".join(str(r.id) for r in stored) or "none"
        raise SessionError(f"{self.path} has no gain schedule {schedule_id} (it has: {ids})")

    def events(self, experiment_id: int | None = None) -> list[tuple[str, str, str]]:
        """(time, kind, message) of recorded events."""
        sql = "SELECT at, kind, message FROM events"
        params: tuple[Any, ...] = ()
        if experiment_id is not None:
            sql += " WHERE experiment_id = ?"
            params = (experiment_id,)
        return [(r[0], r[1], r[2]) for r in self._query(sql + " ORDER BY id", params)]

    def meta(self) -> dict[str, str]:
        return dict(self._query("SELECT key, value FROM meta"))

    def _query(self, sql: str, params: tuple[Any, ...] = ()) -> list[Any]:
        try:
            return self._connection.execute(sql, params).fetchall()
        except sqlite3.Error as error:
            raise SessionError(f"cannot read {self.path}: {error}") from None


class SessionRecorder:
    """Records one run into a session: the runner's :class:`~engine.plant.SampleSink`.

    Samples are buffered and committed whenever :data:`COMMIT_INTERVAL` seconds of wall-clock
    time have passed since the last commit, and at the end of the run.
    """

    def __init__(self, session: Session, commit_interval: float = COMMIT_INTERVAL) -> None:
        self.session = session
        self.commit_interval = commit_interval
        self.experiment_id: int | None = None
        self._buffer: list[tuple[int, float, float, float, float]] = []
        self._count = 0
        self._last_commit = time.monotonic()

    def begin(self, meta: dict[str, Any]) -> None:
        self.experiment_id = self.session._insert_experiment(meta)
        self._last_commit = time.monotonic()

    def record(self, t: float, r: float, u: float, y: float) -> None:
        self._buffer.append((self._count, t, r, u, y))
        self._count += 1
        if time.monotonic() - self._last_commit >= self.commit_interval:
            self.flush()

    def flush(self) -> None:
        """Commit the buffered samples now."""
        if self.experiment_id is None:
            raise SessionError("recorder used before begin()")
        self.session._insert_samples(self.experiment_id, self._buffer)
        self._buffer = []
        self._last_commit = time.monotonic()

    def event(self, kind: str, message: str) -> None:
        """Record a trip, readiness result or fault summary against this run."""
        self.session.add_event(self.experiment_id, kind, message)

    def end(self, status: str, reason: str | None) -> None:
        self.flush()
        assert self.experiment_id is not None
        self.session._finish_experiment(self.experiment_id, status, reason)
        if reason:
            self.session.add_event(self.experiment_id, status, reason)


def _configure(connection: sqlite3.Connection) -> None:
    connection.execute("PRAGMA journal_mode=WAL")
    # NORMAL is durable against the death of this process (the WAL is in the OS page cache);
    # only a power cut can lose the last transactions, and never corrupts the file.
    connection.execute("PRAGMA synchronous=NORMAL")
    connection.execute("PRAGMA foreign_keys=ON")


@contextmanager
def _transaction(connection: sqlite3.Connection) -> Iterator[None]:
    connection.execute("BEGIN IMMEDIATE")
    try:
        yield
    except BaseException:
        connection.execute("ROLLBACK")
        raise
    connection.execute("COMMIT")


def _nullable(value: float) -> float | None:
    return None if not math.isfinite(value) else value


def _optional_float(value: Any) -> float | None:
    return None if value is None else float(value)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.floating | np.integer):
        return value.item()
    return str(value)
