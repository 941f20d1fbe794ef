"""Teleoperation (manipulation/station/teleop.py, chapter 2) through MeshCat's page in a real
browser: the gripper button clicked in headless chromium's MeshCat page closes the simulated
gripper. (Chapter 2's executed notebook checks the pose sliders moving the gripper; this checks
what only the page can: a click.)"""

import pytest
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator

from manipulation.station import MakeManipulationStation
from manipulation.station.teleop import GRIPPER_BUTTON, MakeTeleopDiagram

from chromium import NEEDS_CHROMIUM, wait_for

# MeshCat's Controls panel (dat.GUI) draws a button as an element holding its name; a click on
# it bubbles to the button's listener.
FIND = """Array.from(document.querySelectorAll('.dg li *'))
  .filter(e => e.children.length === 0 && e.innerText.trim() === %r)"""
CLICK = (
    "(() => { const found = " + FIND + "; found.forEach(e => e.click()); return found.length })()"
)


@pytest.fixture(scope="module")
def teleop():
    meshcat = Meshcat()
    station = MakeManipulationStation("cabinet.scenario.yaml", meshcat=meshcat)
    yield meshcat, MakeTeleopDiagram(station, meshcat)


@NEEDS_CHROMIUM
def test_the_gripper_button_clicked_in_the_page_closes_the_gripper(teleop, chromium):
    meshcat, parts = teleop
    simulator = Simulator(parts.diagram)
    simulator.AdvanceTo(0.5)
    context = parts.station.GetMyContextFromRoot(simulator.get_context())
    width = parts.station.GetOutputPort("wsg_state_measured")
    assert width.Eval(context)[0] > 0.09  # open
    page = chromium(meshcat.web_url())
    try:
        wait_for("the button", lambda: page.evaluate(f"({FIND % GRIPPER_BUTTON}).length"), 90)
        assert page.evaluate(CLICK % GRIPPER_BUTTON) == 1
        wait_for("the click", lambda: parts.button.clicks() == 1, 30)
    finally:
        page.close()
    simulator.AdvanceTo(1.5)
    assert width.Eval(context)[0] < 0.01  # closed
