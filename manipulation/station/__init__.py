"""The station: scenario data to the ManipulationStation Diagram (thesis ch. 3).

`LoadScenario` reads a scenario (YAML) into typed dataclasses; `MakeManipulationStation` builds
the simulated station from it, or, with `hardware=True`, the same hardware ports over LCM.
`ports` names every port, and which ones only a simulation has.
"""

from manipulation.station.ports import (
    CAMERA_SIMULATION_ONLY_PORTS,
    HARDWARE_INPUT_PORTS,
    HARDWARE_OUTPUT_PORTS,
    SIMULATION_ONLY_OUTPUT_PORTS,
    camera_ports,
)
from manipulation.station.scenario import (
    Camera,
    CameraIntrinsics,
    LoadScenario,
    Manipuland,
    Pose,
    RandomPose,
    Scenario,
    ScenarioError,
)
from manipulation.station.station import MakeManipulationStation, ManipulationStation

__all__ = [
    "CAMERA_SIMULATION_ONLY_PORTS", "Camera", "CameraIntrinsics", "HARDWARE_INPUT_PORTS", "HARDWARE_OUTPUT_PORTS",
    "LoadScenario", "MakeManipulationStation", "ManipulationStation", "Manipuland", "Pose",
    "RandomPose", "SIMULATION_ONLY_OUTPUT_PORTS", "Scenario", "ScenarioError", "camera_ports",
]
