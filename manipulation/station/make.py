"""MakeManipulationStation: the one entry point to the station, simulated or on hardware.

The simulated station (`station.py`) and the hardware one over LCM (`hardware.py`) export the
same hardware ports, so a student's diagram takes either; this is the one place that chooses,
so that neither of the two modules needs the other's builder.
"""

from __future__ import annotations

from pathlib import Path

from manipulation.station.hardware import MakeHardwareStation
from manipulation.station.scenario import LoadScenario, Scenario
from manipulation.station.station import MakeSimulatedStation, ManipulationStation


def MakeManipulationStation(
    scenario: Scenario | str | Path, meshcat=None, hardware=False, *, lcm=None, wait_for_robot=10.0
) -> ManipulationStation:
    """Builds the ManipulationStation Diagram for `scenario` (a Scenario, or a file name that
    LoadScenario understands). With `hardware=True` it builds the same hardware ports over LCM
    instead (see `hardware.py`; `lcm` defaults to Drake's default LCM URL; initialisation waits
    `wait_for_robot` seconds for the robot's first status). With `meshcat`, the scene and its
    contact forces are drawn there."""
    if not isinstance(scenario, Scenario):
        scenario = LoadScenario(filename=scenario)
    if hardware:
        return MakeHardwareStation(
            scenario, meshcat=meshcat, lcm=lcm, wait_for_robot=wait_for_robot
        )
    return MakeSimulatedStation(scenario, meshcat=meshcat)


__all__ = ["MakeManipulationStation"]
