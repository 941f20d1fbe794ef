"""Meshcat, seen through a real browser: Debian's chromium, headless.

Meshcat's own tests stop at the server; these load the page in chromium with
software WebGL (SwiftShader), take screenshots, and check that the scene's
pixels differ from an empty Meshcat's where the object is. They cover the live
server and the standalone HTML file that record_to_html writes.
"""

import gc
import urllib.request

import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from manipulation.visualization import (
    AddMeshcatVisualizers,
    StartMeshcat,
    record_to_html,
)

from chromium import NEEDS_CHROMIUM, changed_fraction, middle, orange, screenshot

pytestmark = NEEDS_CHROMIUM

# A red box resting on a grey table at the world origin, where Meshcat's
# default camera looks, so it lands in the middle of the screenshot.
TABLE_AND_BOX_SDF = """<?xml version="1.0"?>
<sdf version="1.7">
  <model name="table_and_box">
    <link name="table">
      <visual name="visual">
        <geometry><box><size>0.8 0.8 0.1</size></box></geometry>
        <material><diffuse>0.3 0.3 0.35 1</diffuse></material>
      </visual>
    </link>
    <joint name="table_weld" type="fixed">
      <parent>world</parent>
      <child>table</child>
    </joint>
    <link name="box">
      <pose>0 0 0.2 0 0 0</pose>
      <visual name="visual">
        <geometry><box><size>0.3 0.3 0.3</size></box></geometry>
        <material><diffuse>0.9 0.1 0.1 1</diffuse></material>
      </visual>
    </link>
    <joint name="box_weld" type="fixed">
      <parent>table</parent>
      <child>box</child>
    </joint>
  </model>
</sdf>
"""


def build_scene(meshcat):
    """Returns (diagram, simulator) of the table and box, visualized in
    ``meshcat`` through the station-style `query_object` port."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 1e-3)
    Parser(plant).AddModelsFromString(TABLE_AND_BOX_SDF, "sdf")
    plant.Finalize()
    AddMeshcatVisualizers(builder, meshcat, scene_graph.get_query_output_port())
    diagram = builder.Build()
    return diagram, Simulator(diagram)


@pytest.fixture
def meshcat_scene():
    """A Meshcat showing the real ManipulationStation (cabinet setup), published through the
    visualizers that MakeManipulationStation adds."""
    from manipulation.station import LoadScenario, MakeManipulationStation

    meshcat = StartMeshcat()
    meshcat.Delete()  # whatever earlier tests in this process left there
    scenario = LoadScenario(filename="cabinet")
    scenario.cameras = []
    station = MakeManipulationStation(scenario, meshcat=meshcat)
    context = station.CreateDefaultContext()
    station.ForcedPublish(context)
    yield meshcat
    meshcat.Delete()


def assert_object_shown(scene, empty):
    changed = changed_fraction(middle(scene), middle(empty))
    # The table and box fill about a quarter of the middle; the grid and the
    # background around them are the same in both pictures.
    assert changed > 0.1, f"only {changed:.1%} of the middle pixels changed"
    left_edge = changed_fraction(scene[:, :100], empty[:, :100])
    assert left_edge < 0.01, f"{left_edge:.1%} of the left edge changed"


def assert_red_box_shown(scene):
    pixels = middle(scene)
    red = np.mean((pixels[..., 0] > 150) & (pixels[..., 1] < 80))
    assert red > 0.02, f"only {red:.1%} of the middle pixels are red"


def test_live_meshcat_shows_the_station(meshcat_scene, tmp_path):
    url = meshcat_scene.web_url()
    scene = screenshot(url, tmp_path / "scene.png")
    meshcat_scene.Delete("/drake/scene/iiwa")
    without_robot = screenshot(url, tmp_path / "without_robot.png")
    meshcat_scene.Delete()
    empty = screenshot(url, tmp_path / "empty.png")
    assert_object_shown(scene, empty)
    # The robot's own pixels: orange links that vanish when the robot is deleted.
    robot_pixels = changed_fraction(scene, without_robot)
    assert robot_pixels > 0.003, f"only {robot_pixels:.1%} of the pixels are the robot's"
    assert orange(scene) > 0.002 and orange(without_robot) < 0.2 * orange(scene), (
        orange(scene),
        orange(without_robot),
    )


def test_recorded_html_shows_the_scene_without_a_server(tmp_path):
    # A Meshcat of this test's own, so that its server can be shut down before
    # the browser opens the file.
    meshcat = Meshcat(MeshcatParams(port=0))
    empty_html = tmp_path / "empty.html"
    empty_html.write_text(meshcat.StaticHtml(), encoding="utf-8")
    diagram, simulator = build_scene(meshcat)
    html = record_to_html(simulator, meshcat, 0.1, tmp_path / "scene.html")
    url = meshcat.web_url()
    del simulator, diagram, meshcat
    gc.collect()
    with pytest.raises(OSError):  # the server is gone
        urllib.request.urlopen(url, timeout=5)
    scene = screenshot(html.as_uri(), tmp_path / "scene.png")
    empty = screenshot(empty_html.as_uri(), tmp_path / "empty.png")
    assert_object_shown(scene, empty)
    # The file carries the geometry's colours, not just its shape.
    assert_red_box_shown(scene)
