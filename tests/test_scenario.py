"""Scenario loading: the shipped scenarios load, and every bad scenario gives one clear error."""

import pytest

from manipulation.station import (
    SCENARIO_DIR,
    LoadScenario,
    Scenario,
    ScenarioError,
    scenario_cameras,
)


def test_shipped_scenarios_load():
    for name in ("cabinet", "clutter_bins"):
        s = LoadScenario(filename=SCENARIO_DIR / f"{name}.scenario.yaml")
        assert isinstance(s, Scenario) and s.setup == name
        assert len(s.manipulands) == 6
        assert [c.name for c in scenario_cameras(s)] == ["0", "1", "2"]
    assert LoadScenario(filename="cabinet").setup == "cabinet"  # a bare name finds the shipped one


def test_data_as_text_or_dict():
    a = LoadScenario(data="setup: clutter_bins\nseed: 3\ncameras: []")
    b = LoadScenario(data={"setup": "clutter_bins", "seed": 3, "cameras": []})
    assert a == b and a.cameras == [] and a.seed == 3


def test_camera_names_may_be_numbers():
    s = LoadScenario(
        data={"cameras": [{"name": 0, "pose": {"xyz": [1, 0, 1], "look_at": [0, 0, 0]}}]}
    )
    assert s.cameras[0].name == "0"


BAD = [
    ({"setup": "kitchen"}, "scenario.setup", "use one of"),
    ({"setup": "cabinett"}, "scenario.setup", "did you mean 'cabinet'"),
    (
        {"manipulands": [{"model": "011_banana", "pose": {"xyz": [0.5, 0, 0.1]}}]},
        "scenario.manipulands[0].model",
        "unknown object",
    ),
    ({"time_step": 0}, "scenario.time_step", "must be positive"),
    ({"time_step": -0.001}, "scenario.time_step", "must be positive"),
    (
        {
            "cameras": [
                {"name": "a", "pose": {"xyz": [1, 0, 1], "look_at": [0, 0, 0]}},
                {"name": "a", "pose": {"xyz": [1, 1, 1], "look_at": [0, 0, 0]}},
            ]
        },
        "scenario.cameras[1].name",
        "duplicate camera name",
    ),
    ({"time_stpe": 0.002}, "scenario.time_stpe", "did you mean 'time_step'"),
    (
        {
            "manipulands": [
                {"model": "005_tomato_soup_can", "pose": {"xyz": [0.5, 0, 0.1], "rpy": [0, 0, 0]}}
            ]
        },
        "scenario.manipulands[0].pose.rpy",
        "did you mean 'rpy_deg'",
    ),
    ({"seed": "zero"}, "scenario.seed", "expected a whole number"),
    (
        {"manipulands": [{"model": "005_tomato_soup_can"}]},
        "scenario.manipulands[0]",
        "exactly one of 'pose'",
    ),
    (
        {"manipulands": [{"model": "005_tomato_soup_can", "pose": {"xyz": [0.5, 0]}}]},
        "scenario.manipulands[0].pose.xyz",
        "expected 3 numbers",
    ),
    (
        {"manipulands": [{"model": "005_tomato_soup_can", "random_pose": {"x": [1, 0]}}]},
        "scenario.manipulands[0].random_pose.x",
        "low > high",
    ),
    (
        {
            "manipulands": [
                {"model": "005_tomato_soup_can", "pose": {"xyz": [0.5, 0, 0.1]}},
                {"model": "005_tomato_soup_can", "pose": {"xyz": [0.5, 0.2, 0.1]}},
            ]
        },
        "scenario.manipulands[1].name",
        "used twice",
    ),
    ({"cameras": [{"name": "a", "rate": 0}]}, "scenario.cameras[0].rate", "must be positive"),
    ({"iiwa_initial_position": [0, 0, 0]}, "scenario.iiwa_initial_position", "expected 7"),
    ({"wsg_initial_position": 0.2}, "scenario.wsg_initial_position", "0 to 0.11"),
]


@pytest.mark.parametrize("data,field,fix", BAD, ids=[b[1] + ":" + b[2] for b in BAD])
def test_bad_scenarios_name_the_field_and_the_fix(data, field, fix):
    with pytest.raises(ScenarioError) as e:
        LoadScenario(data=data)
    message = str(e.value)
    assert message.startswith(field), message
    assert fix in message, message


def test_bad_yaml_and_missing_file():
    with pytest.raises(ScenarioError, match="not valid YAML"):
        LoadScenario(data="setup: [cabinet")
    with pytest.raises(ScenarioError, match="does not exist.*the shipped scenarios are"):
        LoadScenario(filename="no_such.scenario.yaml")
    with pytest.raises(ScenarioError, match="exactly one of"):
        LoadScenario()
