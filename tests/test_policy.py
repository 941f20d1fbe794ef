"""The Gradescope policies (autograder/policy.py): the late policy read from the submission
metadata, the visibility of each check (a hidden check carries no points), the leaderboard, and
a clear message for every malformed file. No notebook is graded here; the zip's run_autograder
applies them end to end in tests/test_autograder.py."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile

import pytest

from autograder import paths
from autograder.policy import (
    LatePolicy,
    PolicyError,
    apply,
    read_metadata,
    visibility_of,
    visibility_overrides,
)
from autograder.results import CheckResult, GradeResult, gradescope_results

DUE = "2026-03-01T23:59:00.000000-05:00"


def metadata(tmp_path, created_at, due=DUE, **extra):
    """A submission_metadata.json in Gradescope's documented layout."""
    data = {
        "id": 123456,
        "created_at": created_at,
        "assignment": {
            "due_date": due,
            "late_due_date": "2026-03-08T23:59:00.000000-05:00",
            "id": 25828,
            "title": "ICP",
            "total_points": "10.0",
        },
        "users": [{"email": "student@example.com", "id": 1234, "name": "Student User"}],
        "previous_submissions": [
            {"submission_time": "2026-02-28T10:00:00-05:00", "score": 4.0, "results": {}}
        ],
    } | extra
    path = tmp_path / "submission_metadata.json"
    path.write_text(json.dumps(data))
    return path


def results(*checks, exercise="perception/icp"):
    return gradescope_results([GradeResult(exercise=exercise, submission="x", checks=list(checks))])


def test_metadata_is_read_as_gradescope_writes_it(tmp_path):
    m = read_metadata(metadata(tmp_path, "2026-03-02T00:30:00.000000-05:00"))
    assert m.user_ids == ("1234",) and m.previous_submissions == 1
    assert m.days_late() == 1  # 31 minutes late is a day late
    m = read_metadata(metadata(tmp_path, "2026-03-04T00:00:00-05:00"))
    assert m.days_late() == 3
    assert read_metadata(metadata(tmp_path, "2026-03-01T12:00:00-05:00")).days_late() == 0
    assert read_metadata(metadata(tmp_path, "2026-03-09T00:00:00Z", due=None)).days_late() == 0
    assert read_metadata(tmp_path / "missing.json") is None


@pytest.mark.parametrize(
    "content, words",
    [
        ("{ not json", "is not valid JSON"),
        ("[]", "has no 'created_at'"),
        ('{"created_at": "yesterday"}', "is not an ISO 8601 time"),
        ('{"created_at": "2026-03-02T00:30:00"}', "has no time zone"),
        ('{"created_at": "2026-03-02T00:30:00Z", "users": {"id": 1}}', "'users' is not a list"),
        (
            '{"created_at": "2026-03-02T00:30:00Z", "assignment": {"due_date": "soon"}}',
            "assignment.due_date",
        ),
    ],
)
def test_malformed_metadata_is_named(tmp_path, content, words):
    path = tmp_path / "submission_metadata.json"
    path.write_text(content)
    with pytest.raises(PolicyError, match=words):
        read_metadata(path)


def test_the_late_policy_takes_a_share_a_day_up_to_its_cap(tmp_path):
    late = LatePolicy.from_config({"per_day": 0.1, "cap": 0.3})
    assert [late.penalty(d) for d in (0, 1, 2, 5)] == [0, 0.1, 0.2, 0.3]
    check = CheckResult("points", 10, 10)
    on_time = apply(results(check), late, read_metadata(metadata(tmp_path, DUE)))
    assert on_time["score"] == 10 and "late" not in on_time["output"]
    two_days = apply(
        results(check), late, read_metadata(metadata(tmp_path, "2026-03-03T10:00:00-05:00"))
    )
    assert two_days["score"] == 8
    assert "Submitted 2 days after the due date: -20 %" in two_days["output"]
    assert two_days["tests"][-1]["name"] == "late submission"
    week = apply(
        results(check), late, read_metadata(metadata(tmp_path, "2026-03-08T10:00:00-05:00"))
    )
    assert week["score"] == 7  # capped at 30 %
    unknown = apply(results(check), late, None)
    assert unknown["score"] == 10 and "could not be applied" in unknown["output"]
    assert apply(results(check), LatePolicy(), None)["score"] == 10  # no policy: nothing lost


@pytest.mark.parametrize(
    "config, words",
    [
        ({"per_day": 2}, "between 0 and 1"),
        ({"per_day": 0.1, "every": 3}, "late_policy must be"),
        ("strict", "late_policy must be"),
    ],
)
def test_a_malformed_late_policy_is_named(config, words):
    with pytest.raises(PolicyError, match=words):
        LatePolicy.from_config(config)


def test_a_hidden_check_carries_no_points_and_after_due_date_counts():
    data = apply(
        results(
            CheckResult("ports", 2, 2),
            CheckResult("points", 6, 3, "half the points are off", visibility="hidden"),
            CheckResult("diagram", 2, 2, visibility="after_due_date"),
        ),
        LatePolicy(),
        None,
    )
    tests = {t["name"]: t for t in data["tests"]}
    assert tests["points"]["score"] == tests["points"]["max_score"] == 0
    assert "carries no points: 3 of 6" in tests["points"]["output"]
    assert tests["points"]["visibility"] == "hidden"
    assert tests["diagram"]["max_score"] == 2 and tests["diagram"]["visibility"] == "after_due_date"
    assert data["score"] == 4 == sum(t["score"] for t in data["tests"])


def test_visibility_is_the_instructors_choice_per_check():
    overrides = visibility_overrides(
        {"perception/icp:pose": "hidden", "icp:iterations": "after_due_date", "diagram": "hidden"}
    )
    assert visibility_of(overrides, "perception/icp", "pose", "visible") == "hidden"
    assert visibility_of(overrides, "perception/icp", "iterations", "visible") == "after_due_date"
    assert visibility_of(overrides, "planning/plan_runner", "diagram", "visible") == "hidden"
    assert visibility_of(overrides, "perception/icp", "rmse", "visible") == "visible"
    with pytest.raises(PolicyError, match="must be one of"):
        visibility_overrides({"pose": "secret"})


def test_a_measure_becomes_a_leaderboard_entry():
    data = results(
        CheckResult("refined", 4, 4, measure={"name": "accuracy", "value": 0.93, "order": "desc"}),
        CheckResult("ports", 1, 1),
    )
    assert data["leaderboard"] == [{"name": "accuracy", "value": 0.93, "order": "desc"}]
    assert "leaderboard" not in results(CheckResult("ports", 1, 1))
    with pytest.raises(ValueError, match="'asc' or 'desc'"):
        CheckResult("refined", 1, 1, measure={"name": "a", "value": 1, "order": "up"})


def test_the_zip_carries_the_policies_and_bad_options_are_refused(tmp_path):
    zip_path = tmp_path / "autograder.zip"
    command = [sys.executable, "-m", "autograder", "gradescope", "--out", str(zip_path)]
    done = subprocess.run(
        command
        + ["--exercise", "perception/icp", "--late-per-day", "0.1", "--late-cap", "0.3"]
        + ["--visibility", "icp:iterations=after_due_date"],
        capture_output=True,
        text=True,
        cwd=paths.ROOT,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    with zipfile.ZipFile(zip_path) as z:
        config = json.loads(z.read("autograder_config.json"))
    assert config["recommended_settings"]["memory_gb"] >= 1.5  # the footprint benchmark's
    del config["recommended_settings"]
    assert config == {
        "exercises": ["perception/icp"],
        "late_policy": {"per_day": 0.1, "cap": 0.3},
        "visibility": {"icp:iterations": "after_due_date"},
        "variants": False,
    }
    for extra, words in (
        (["--visibility", "iterations"], "CHECK=VISIBILITY"),
        (["--visibility", "iterations=secret"], "must be one of"),
        (["--late-per-day", "1.5"], "between 0 and 1"),
    ):
        done = subprocess.run(
            command + extra, capture_output=True, text=True, cwd=paths.ROOT, timeout=300
        )
        assert done.returncode == 2 and words in done.stderr, done.stderr
