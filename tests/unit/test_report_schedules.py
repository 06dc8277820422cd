"""A stored gain schedule in the session report (sessions/report.py), Markdown and HTML.

Reference values: the rows must show the numbers stored for each point (formatted to 4
significant digits, 3 for d/τ, fit, Kc and Ti), sorted by operating level as the thesis's
Tables 2.3–2.5 are, with the experiment and model each row came from, and the failed points
after them with their reason; a session without schedules shows no schedule section.
"""

from __future__ import annotations

from pathlib import Path

from sessions import Session
from sessions.report import html_report, markdown_report, schedule_rows


def _entry(level: float, K: float, tau: float, d: float) -> dict[str, object]:
    return {
        "input_level": level,
        "step": 5.0,
        "output_level": 7.00249,
        "output_after": 9.6,
        "K": K,
        "tau": tau,
        "d": d,
        "ratio": d / tau,
        "fit_percent": 93.21,
        "warnings": ["the step is small | noisy"] if level == 20.0 else [],
        "model": {"structure": "fopdt", "K": K, "tau": tau, "d": d},
    }


def _session_with_schedule(path: Path) -> Session:
    session = Session.create(path)
    plan = {"levels": [50.0, 20.0, 80.0], "step": 5.0, "settle": 30.0, "record": 30.0}
    schedule_id = session.start_schedule("two-point", "ph:seed=1", plan)
    session.add_schedule_point(
        schedule_id,
        input_level=50.0,
        step=5.0,
        experiment_id=None,
        model_id=None,
        entry=_entry(50.0, 0.5347, 0.2536, 1.457),
        tuning={"rule": "simc-pi", "Kc": 0.16271, "Ti": 0.2536, "Td": 0.0},
    )
    session.add_schedule_point(
        schedule_id, input_level=20.0, step=5.0, entry=_entry(20.0, 0.02178, 2.499, 1.84)
    )
    session.add_schedule_point(
        schedule_id, input_level=80.0, step=5.0, failure="no response: the output changed 0.01"
    )
    session.finish_schedule(schedule_id, "stopped")
    return session


def test_the_schedule_table_rows(tmp_path: Path) -> None:
    with _session_with_schedule(tmp_path / "s.tdid") as session:
        (schedule,) = session.schedules()
        rows = schedule_rows(schedule)
    assert [row[0] for row in rows] == ["20", "50", "80"]
    assert rows[1] == [
        "50",
        "5",
        "7.002",
        "0.5347",
        "0.2536",
        "1.457",
        f"{1.457 / 0.2536:.3g}",
        "93.2",
        "0.163",
        "0.254",
        "-",
        "-",
        "-",
    ]
    assert rows[0][8:10] == ["-", "-"]  # no tuning stored for that point
    assert rows[2][2:10] == ["-"] * 8 and rows[2][-1].startswith("failed: no response")


def test_markdown_and_html_show_the_schedule(tmp_path: Path) -> None:
    with _session_with_schedule(tmp_path / "s.tdid") as session:
        markdown = markdown_report(session)
        page = html_report(session)
    assert "## Gain schedule 1" in markdown
    assert "two-point on ph:seed=1: levels 50 20 80, step 5" in markdown
    assert "status stopped; 2 model(s), 1 failed. Kc and Ti by simc-pi (PI)." in markdown
    assert "| u | step | y before | K | τ s | d s | d/τ | fit % | Kc | Ti s |" in markdown
    assert "| 50 | 5 | 7.002 | 0.5347 | 0.2536 | 1.457 |" in markdown
    # A "|" inside a warning must not break the Markdown table.
    assert "the step is small / noisy" in markdown
    assert "<h2>Gain schedule 1</h2>" in page
    assert "<table class='schedule'>" in page and "<td>0.5347</td>" in page
    assert "<td>the step is small | noisy</td>" in page
    assert page.count("<tr>") >= 4  # header + three points


def test_a_session_without_schedules_has_no_schedule_section(tmp_path: Path) -> None:
    with Session.create(tmp_path / "s.tdid") as session:
        assert "Gain schedule" not in markdown_report(session)
        assert "Gain schedule" not in html_report(session)
