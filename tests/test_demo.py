"""The headless demo (`python -m manipulation.tasks.demo`): one whole run on the default
scene, and every file it writes checked; a run too short to finish exits 1; bad arguments
exit 2 with a message that names them.

The demo's run is `run_stowing_with_perception` on the default scene, so its test is also the
issue's check that the stowing task succeeds with perception in the loop (the can found within
5 mm and 2 deg at the first look, the arm clear of the table, perception every period)."""

import base64
import json
import re

import numpy as np
import pytest
from PIL import Image

from manipulation.planning.stowing import SOUP
from manipulation.tasks import demo

OBJECTS = {
    "003_cracker_box",
    "004_sugar_box",
    "005_tomato_soup_can",
    "006_mustard_bottle",
    "009_gelatin_box",
    "010_potted_meat_can",
}


def _meshcat_messages(html: str) -> list[bytes]:
    """The scene messages a standalone MeshCat page replays (base64 data URLs)."""
    return [
        base64.b64decode(m)
        for m in re.findall(
            r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)', html
        )
    ]


def test_the_demo_stows_the_can_and_writes_every_file(tmp_path, capsys):
    out = tmp_path / "demo"
    assert demo.main(["--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "Success: 005_tomato_soup_can on bottom_shelf" in printed
    assert {p.name for p in out.iterdir()} == set(demo.FILES)

    # The replay: MeshCat's page, self-contained (no script or stylesheet from elsewhere), with
    # the scene (the arm, the can, the cabinet) and the recorded animation in it.
    html = (out / "replay.html").read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>") and "MeshCat.Viewer" in html
    assert not re.search(r"<script[^>]*\bsrc=", html) and "<link" not in html
    messages = _meshcat_messages(html)
    scene = b"".join(messages)
    assert scene.count(b"set_object") > 50
    for name in (b"iiwa", SOUP.encode(), b"cabinet"):
        assert name in scene
    assert b"set_animation" in messages[-1]

    # The first look: the camera's size, and the annotated image is the raw one with drawings.
    with (
        Image.open(out / "first_look_annotated.png") as annotated,
        Image.open(out / "first_look_rgb.png") as raw,
    ):
        assert annotated.format == raw.format == "PNG"
        assert annotated.size == raw.size == (640, 480) and annotated.mode == "RGB"
        changed = np.any(np.asarray(annotated) != np.asarray(raw), axis=2).sum()
    assert 1000 < changed < 0.2 * 640 * 480

    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] is True and summary["on"] == "bottom_shelf"
    assert summary["min_table_distance_mm"] > -1.0
    assert 5.0 < summary["task_time_s"] < 40.0
    assert summary["simulated_time_s"] >= summary["task_time_s"]
    assert summary["realtime_factor"] == pytest.approx(
        summary["simulated_time_s"] / summary["wall_time_s"], rel=0.01
    )
    assert summary["perception_updates"] >= summary["task_time_s"] - 1
    first = summary["first_look"]
    assert first["time_s"] == 0.0 and first["camera_image"] == [640, 480]
    assert set(first["found"]) == OBJECTS and set(first["objects"]) == OBJECTS
    can = first["objects"][SOUP]
    assert can["refined"]["translation_mm"] < 5.0 and can["estimate"]["translation_mm"] < 50.0
    assert can["refined"]["rotation_deg"] < 2.0
    # The taps saw the run's own first look: run_stowing_with_perception's measure agrees.
    assert summary["first_pose_error"] == can["refined"]
    for name in ("replay.html", "first_look_annotated.png", "first_look_rgb.png"):
        assert summary["files"][name] == (out / name).stat().st_size
    markdown = (out / "summary.md").read_text()
    assert markdown.startswith("# Stowing with perception (thesis fig. 6-1): success")
    assert f"| {SOUP} | " in markdown and "the shipped scene" in markdown


def test_a_run_that_cannot_finish_exits_1_and_still_writes_its_files(tmp_path, capsys):
    out = tmp_path / "short"
    assert demo.main(["--out", str(out), "--max-time", "0.5"]) == 1
    captured = capsys.readouterr()
    assert "The stowing task failed: not done after" in captured.err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] is False and summary["perception_updates"] == 1
    assert {p.name for p in out.iterdir()} == set(demo.FILES)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--seed", "-3"], "--seed must be a non-negative integer, got -3"),
        (["--seed", "two"], "argument --seed: invalid int value: 'two'"),
        (["--max-time", "0"], "--max-time must be a positive number of seconds, got 0"),
        (["--max-time", "nan"], "--max-time must be a positive number of seconds, got nan"),
        (["--colour", "red"], "unrecognized arguments: --colour red"),
    ],
)
def test_bad_arguments_exit_2_naming_them(argv, message, capsys):
    with pytest.raises(SystemExit) as exit:
        demo.main(argv)
    assert exit.value.code == 2
    assert message in capsys.readouterr().err


def test_an_output_path_that_is_a_file_is_refused(tmp_path, capsys):
    path = tmp_path / "taken"
    path.write_text("")
    with pytest.raises(SystemExit) as exit:
        demo.main(["--out", str(path)])
    assert exit.value.code == 2
    assert f"--out {path} exists and is not a folder" in capsys.readouterr().err


def test_the_tap_passes_the_bundle_through_and_records_the_first_evaluation():
    from pydrake.common.value import Value
    from pydrake.math import RigidTransform

    calls = []
    tap = demo.BundleTap({"note": Value("")}, on_evaluate=calls.append)
    block = demo.BundleTap.__doc__.split(".. pydrake_system::")[1]
    assert "- pose_bundle" in block
    assert [tap.get_input_port(i).get_name() for i in range(tap.num_input_ports())] == [
        "pose_bundle",
        "note",
    ]
    context = tap.CreateDefaultContext()
    X = RigidTransform([0.1, 0.2, 0.3])
    tap.GetInputPort("pose_bundle").FixValue(context, {SOUP: X})
    tap.GetInputPort("note").FixValue(context, "first")
    assert tap.GetOutputPort("pose_bundle").Eval(context)[SOUP].IsExactlyEqualTo(X)
    context.SetTime(1.0)
    tap.GetInputPort("note").FixValue(context, "second")
    tap.GetInputPort("pose_bundle").FixValue(context, {})
    assert tap.GetOutputPort("pose_bundle").Eval(context) == {}
    assert calls == tap.times == [0.0, 1.0]
    assert tap.first["time"] == 0.0 and tap.first["note"] == "first"
    assert tap.first["pose_bundle"][SOUP].IsExactlyEqualTo(X)


def test_progress_is_a_bar_on_a_terminal_and_lines_in_a_log():
    import io

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    for stream, expected in (
        (Terminal(), "12.0/12 s simulated |##########| 4 perception updates"),
        (io.StringIO(), "t =  4.0 s simulated: 2 perception updates"),
    ):
        progress = demo.Progress(40.0, stream)
        for t in (0.0, 4.0, 5.0, 12.0):
            progress(t)
        progress.close(12.0)
        assert expected in stream.getvalue(), stream.getvalue()
