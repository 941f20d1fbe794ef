"""Tests of manipulation.visualization on a small scene built here.

The scene is a box falling onto a welded table, wrapped in a Diagram that
exports `query_object` and `contact_results` the way the station does, so the
helpers are exercised through exported ports without needing the station.
"""

import base64
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Rgba
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LinearSystem

from manipulation import visualization
from manipulation.visualization import (
    AddMeshcatVisualizers,
    MeshcatVisualizers,
    PublishPointCloud,
    StartMeshcat,
    list_ports,
    port_graph_svg,
    record_to_html,
    show_port_graph,
)

REPO = Path(__file__).resolve().parents[1]

BOX_ON_TABLE_SDF = """<?xml version="1.0"?>
<sdf version="1.7">
  <model name="box_on_table">
    <link name="table">
      <collision name="collision">
        <geometry><box><size>0.6 0.6 0.1</size></box></geometry>
      </collision>
      <visual name="visual">
        <geometry><box><size>0.6 0.6 0.1</size></box></geometry>
        <material><diffuse>0.5 0.5 0.5 1</diffuse></material>
      </visual>
    </link>
    <joint name="table_weld" type="fixed">
      <parent>world</parent>
      <child>table</child>
    </joint>
    <link name="box">
      <!-- Above the table (top at z = 0.05) and tilted, so it lands on an
           edge and bounces: a state that is sensitive to any change. -->
      <pose>0 0 0.3 0.3 0.2 0</pose>
      <inertial>
        <mass>0.5</mass>
        <inertia>
          <ixx>0.00083</ixx><iyy>0.00083</iyy><izz>0.00083</izz>
          <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz>
        </inertia>
      </inertial>
      <collision name="collision">
        <geometry><box><size>0.1 0.1 0.1</size></box></geometry>
      </collision>
      <visual name="visual">
        <geometry><box><size>0.1 0.1 0.1</size></box></geometry>
        <material><diffuse>0.9 0.1 0.1 1</diffuse></material>
      </visual>
    </link>
  </model>
</sdf>
"""


def MakeBoxStation(time_step=1e-3):
    """Returns (station, plant): a Diagram exporting the station's simulation
    ports `query_object`, `contact_results` and `plant_state`."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
    Parser(plant).AddModelsFromString(BOX_ON_TABLE_SDF, "sdf")
    plant.Finalize()
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    builder.ExportOutput(plant.get_state_output_port(), "plant_state")
    station = builder.Build()
    station.set_name("station")
    return station, plant


def simulate_box(duration, meshcat=None):
    """Simulates the box scene, with visualizers if given a Meshcat; returns
    (final plant state, simulator, diagram)."""
    builder = DiagramBuilder()
    station, _ = MakeBoxStation()
    builder.AddSystem(station)
    if meshcat is not None:
        AddMeshcatVisualizers(
            builder,
            meshcat,
            station.GetOutputPort("query_object"),
            station.GetOutputPort("contact_results"),
        )
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    x = station.GetOutputPort("plant_state").Eval(
        station.GetMyContextFromRoot(simulator.get_context())
    )
    return np.array(x), simulator, diagram


def free_port():
    with socket.socket() as s:
        s.bind(("", 0))
        return s.getsockname()[1]


def scene_messages(html):
    """Decodes the msgpack scene messages that StaticHtml embeds as base64."""
    chunks = re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)', html)
    return [base64.b64decode(chunk) for chunk in chunks]


def test_start_meshcat_is_a_singleton(capsys):
    first = StartMeshcat()
    second = StartMeshcat()
    assert first is second
    # Printed at most once: an earlier test may have started it already.
    assert capsys.readouterr().out.count("Meshcat is at") <= 1


def test_start_meshcat_prints_once_and_honours_port_env():
    # A fresh process, so that this call is the one that starts the server.
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO), **{visualization.MESHCAT_PORT_ENV: str(port)})
    code = (
        "from manipulation.visualization import RunningMeshcat, StartMeshcat\n"
        "assert RunningMeshcat() is None\n"  # it never starts one
        "a = StartMeshcat()\n"
        "b = StartMeshcat()\n"
        "assert a is b and RunningMeshcat() is a\n"
        "print('port', a.port())\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("Meshcat is at") == 1
    assert f"Meshcat is at http://localhost:{port}" in result.stdout
    assert f"port {port}" in result.stdout


def test_visualizers_do_not_change_the_simulation():
    x_without, _, _ = simulate_box(1.0)
    meshcat = StartMeshcat()
    x_with, _, diagram = simulate_box(1.0, meshcat)
    # The box fell and came to rest on the table (top at z = 0.05), so contact
    # was active and the contact visualizer had forces to draw.
    z_box = x_with[6]  # positions are [quaternion (4), xyz (3)], then velocity
    assert 0.09 < z_box < 0.11
    assert meshcat.HasPath("/drake/scene_contact_forces")
    assert np.array_equal(x_with, x_without)  # bit-identical
    names = {system.get_name() for system in diagram.GetSystems()}
    assert {"meshcat_visualizer(scene)", "meshcat_contact_visualizer"} <= names


def test_add_meshcat_visualizers_returns_named_tuple():
    builder = DiagramBuilder()
    station, _ = MakeBoxStation()
    builder.AddSystem(station)
    visualizers = AddMeshcatVisualizers(
        builder, StartMeshcat(), station.GetOutputPort("query_object"), prefix="only_scene"
    )
    assert isinstance(visualizers, MeshcatVisualizers)
    assert visualizers.scene is not None
    assert visualizers.contact is None


def test_record_to_html(tmp_path):
    meshcat = StartMeshcat()
    _, simulator, _ = simulate_box(0.0, meshcat)
    path = record_to_html(simulator, meshcat, 0.5, tmp_path / "box.html")
    assert path == tmp_path / "box.html"
    assert simulator.get_context().get_time() == pytest.approx(0.5)
    html = path.read_text(encoding="utf-8")
    # Standalone: no script or data is fetched from the server or elsewhere.
    assert not re.search(r"<script[^>]*\bsrc=", html)
    assert meshcat.web_url() not in html
    messages = scene_messages(html)
    box_objects = [
        m for m in messages if b"set_object" in m and b"/drake/scene/box_on_table/box" in m
    ]
    assert box_objects, "the box's geometry is not in the file"
    animations = [m for m in messages if b"set_animation" in m]
    assert len(animations) == 1
    assert b"/drake/scene/box_on_table/box" in animations[0]


def test_port_graph_svg_names_the_systems():
    builder = DiagramBuilder()
    source = builder.AddNamedSystem("reference", ConstantVectorSource(np.array([1.0])))
    plant = builder.AddNamedSystem(
        "first_order_plant", LinearSystem([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    )
    builder.Connect(source.get_output_port(), plant.get_input_port())
    diagram = builder.Build()
    diagram.set_name("loop")
    svg = port_graph_svg(diagram)
    assert svg.lstrip().startswith("<?xml") and "</svg>" in svg
    for text in ["reference", "first_order_plant", "ConstantVectorSource", "LinearSystem", "loop"]:
        assert text in svg
    # Depth 0 draws the Diagram as one block: its children disappear.
    assert "first_order_plant" not in port_graph_svg(diagram, max_depth=0)
    picture = show_port_graph(diagram)
    assert "first_order_plant" in picture.data


def test_port_graph_without_graphviz_names_the_package(monkeypatch):
    monkeypatch.setattr(visualization.shutil, "which", lambda name: None)
    with pytest.raises(RuntimeError, match="graphviz"):
        port_graph_svg(LinearSystem([[-1.0]], [[1.0]], [[1.0]], [[0.0]]))


def test_list_ports_of_a_vector_system():
    plant = LinearSystem([[-1.0, 0.0], [0.0, -2.0]], [[1.0], [1.0]], np.eye(2), np.zeros((2, 1)))
    plant.set_name("plant")
    assert list_ports(plant) == "\n".join(
        [
            "LinearSystem 'plant'",
            "direction  index  name  kind    size/type",
            "input      0      u0    vector  1",
            "output     0      y0    vector  2",
        ]
    )


def test_list_ports_of_the_station_like_diagram():
    station, _ = MakeBoxStation()
    table = list_ports(station)
    lines = table.splitlines()
    assert lines[0] == "Diagram 'station'"
    assert re.search(r"^output +0 +query_object +abstract +QueryObject$", table, re.M)
    assert re.search(r"^output +1 +contact_results +abstract +ContactResults$", table, re.M)
    assert re.search(r"^output +2 +plant_state +vector +13$", table, re.M)
    assert not any(line.startswith("input") for line in lines)


def test_publish_point_cloud():
    meshcat = StartMeshcat()
    rng = np.random.default_rng(0)
    cloud = PointCloud(100)
    cloud.mutable_xyzs()[:] = rng.uniform(-0.1, 0.1, (3, 100))
    PublishPointCloud(meshcat, "test/cloud_grey", cloud)
    PublishPointCloud(meshcat, "test/cloud_blue", cloud, point_size=0.01, rgba=(0.1, 0.1, 0.9, 1.0))
    coloured = PointCloud(100, Fields(BaseField.kXYZs | BaseField.kRGBs))
    coloured.mutable_xyzs()[:] = cloud.xyzs()
    coloured.mutable_rgbs()[:] = 200
    PublishPointCloud(meshcat, "test/cloud_rgb", coloured, rgba=Rgba(1, 0, 0))
    for name in ["cloud_grey", "cloud_blue", "cloud_rgb"]:
        assert meshcat.HasPath(f"/drake/test/{name}")
    meshcat.Delete("test")
