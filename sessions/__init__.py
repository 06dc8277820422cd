"""Session files: everything a commissioning session records, in one SQLite file."""

from sessions.store import (
    ExperimentRecord,
    ModelRecord,
    SchedulePointRecord,
    ScheduleRecord,
    Session,
    SessionError,
    SessionRecorder,
    StoredSamples,
    TuningRecord,
    default_session_path,
)

__all__ = [
    "ExperimentRecord",
    "ModelRecord",
    "SchedulePointRecord",
    "ScheduleRecord",
    "Session",
    "SessionError",
    "SessionRecorder",
    "StoredSamples",
    "TuningRecord",
    "default_session_path",
]
