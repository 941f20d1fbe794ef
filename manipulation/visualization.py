"""Meshcat and diagram-picture helpers shared by every chapter.

Meshcat shows the 3D scene (live in a browser, or as a standalone HTML file);
Graphviz draws a System's port graph; `list_ports` prints the same contract as
text, which is what tests and nbval can compare.
"""

import os
import shutil
import subprocess
from pathlib import Path
from typing import NamedTuple, Optional

from pydrake.common import pretty_class_name
from pydrake.geometry import (
    Meshcat,
    MeshcatParams,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Rgba,
    Role,
)
from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams
from pydrake.systems.framework import PortDataType

# Set this to a port number to make StartMeshcat() listen there (e.g. a port
# forwarded out of a Docker container). Unset, Drake picks the first free port
# from 7000.
MESHCAT_PORT_ENV = "MANIPULATION_MESHCAT_PORT"
# Set this to 0.0.0.0 to serve beyond localhost (the Dockerfile does, so that the
# container's published ports reach Meshcat).
MESHCAT_HOST_ENV = "MANIPULATION_MESHCAT_HOST"

# The one Meshcat of this process. Each Meshcat is an http server; a notebook
# that re-runs its set-up cell must get the same one back, not a second server
# on the next port (the open browser tab would then show a stale scene).
_meshcat = None


def StartMeshcat():
    """Returns this process's Meshcat, starting it on the first call.

    The URL is printed once, when the server starts. If the environment
    variable ``MANIPULATION_MESHCAT_PORT`` is set, the server listens on that
    port (and fails loudly if it is taken, rather than silently moving).
    """
    global _meshcat
    if _meshcat is None:
        params = MeshcatParams()
        port = os.environ.get(MESHCAT_PORT_ENV, "").strip()
        if port:
            if not port.isdigit():
                raise ValueError(f"{MESHCAT_PORT_ENV}={port!r} is not a port number")
            params.port = int(port)
        host = os.environ.get(MESHCAT_HOST_ENV, "").strip()
        if host:
            params.host = host
        _meshcat = Meshcat(params)
        print(f"Meshcat is at {_meshcat.web_url()}")
    return _meshcat


def RunningMeshcat():
    """This process's Meshcat if StartMeshcat has started it, else None (never starts one):
    for tools that save what a notebook drew, such as the course site's replays."""
    return _meshcat


class MeshcatVisualizers(NamedTuple):
    """What AddMeshcatVisualizers added; ``contact`` is None without contacts."""

    scene: MeshcatVisualizer
    contact: Optional[ContactVisualizer]


def AddMeshcatVisualizers(
    builder,
    meshcat,
    query_object_port,
    contact_results_port=None,
    *,
    prefix="scene",
    delete_on_initialization_event=True,
):
    """Adds Drake's Meshcat visualizers to ``builder``, fed from output ports.

    Taking ports (not a plant and a SceneGraph) lets a chapter visualize a
    station Diagram through its exported ``query_object`` and
    ``contact_results`` ports without reaching inside it.

    The scene is drawn from the illustration role under ``/drake/{prefix}``;
    contact forces, if ``contact_results_port`` is given, under
    ``/drake/{prefix}_contact_forces`` (a sibling, so that clearing the scene
    on initialization cannot delete the arrows).

    The visualizers only publish: they add no state and no discrete or
    continuous update, so a discrete-time plant (like the station's) steps
    bit-identically with or without them. A continuous-time plant's error-
    controlled integrator would, however, also stop at each publish time.

    Returns:
        MeshcatVisualizers(scene, contact), a named tuple.
    """
    scene = MeshcatVisualizer.AddToBuilder(
        builder,
        query_object_port,
        meshcat,
        MeshcatVisualizerParams(
            role=Role.kIllustration,
            prefix=prefix,
            delete_on_initialization_event=delete_on_initialization_event,
        ),
    )
    contact = None
    if contact_results_port is not None:
        contact = ContactVisualizer.AddToBuilder(
            builder,
            contact_results_port,
            query_object_port,
            meshcat,
            ContactVisualizerParams(
                prefix=f"{prefix}_contact_forces",
                delete_on_initialization_event=delete_on_initialization_event,
            ),
        )
    return MeshcatVisualizers(scene, contact)


def _as_rgba(rgba):
    if rgba is None or isinstance(rgba, Rgba):
        return rgba
    return Rgba(*rgba)


def PublishPointCloud(meshcat, path, cloud, point_size=0.003, rgba=None):
    """Shows the Drake PointCloud ``cloud`` at ``path`` in Meshcat.

    A cloud with colours (``cloud.has_rgbs()``) is drawn in its own colours;
    otherwise in ``rgba`` (an Rgba or 4 numbers), Drake's light grey if None.
    ``point_size`` is in metres; the default suits the station's cameras.
    """
    rgba = _as_rgba(rgba)
    if rgba is None:
        meshcat.SetObject(path, cloud, point_size=point_size)
    else:
        meshcat.SetObject(path, cloud, point_size=point_size, rgba=rgba)


def record_to_html(simulator, meshcat, duration, filename):
    """Simulates ``duration`` seconds more while recording, then saves the
    recording as a standalone HTML file and returns its Path.

    The file embeds Meshcat's javascript and every scene message, so it plays
    in any browser after this process (and its server) is gone. The recording
    stays published on the live server too.
    """
    # StartRecording merges with earlier frames; start from a clean animation
    # so that a re-run cell does not replay the previous run as well.
    meshcat.DeleteRecording()
    meshcat.StartRecording()
    simulator.AdvanceTo(simulator.get_context().get_time() + duration)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    path = Path(filename)
    path.write_text(meshcat.StaticHtml(), encoding="utf-8")
    return path


def port_graph_svg(system, max_depth=1):
    """Returns the SVG text of ``system``'s port graph, drawn by Graphviz."""
    dot = shutil.which("dot")
    if dot is None:
        raise RuntimeError(
            "Drawing a port graph needs Graphviz's `dot` program, which is not "
            "on PATH. Install the Debian package `graphviz` "
            "(apt-get install graphviz)."
        )
    result = subprocess.run(
        [dot, "-Tsvg"],
        input=system.GetGraphvizString(max_depth=max_depth),
        capture_output=True,
        text=True,
        timeout=60,
    )
    if result.returncode != 0:
        raise RuntimeError(f"dot failed: {result.stderr.strip()}")
    return result.stdout


def show_port_graph(system, max_depth=1):
    """Returns ``system``'s port graph as an IPython SVG; a notebook shows it.

    ``max_depth`` is how many levels of nested Diagrams to open (0 draws a
    Diagram as a single block).
    """
    # IPython is imported here so that the library imports without Jupyter.
    from IPython.display import SVG

    return SVG(port_graph_svg(system, max_depth=max_depth))


def _port_row(direction, port):
    if port.get_data_type() == PortDataType.kVectorValued:
        return (direction, str(int(port.get_index())), port.get_name(), "vector", str(port.size()))
    try:
        value_type = pretty_class_name(type(port.Allocate()))
        # Value[QueryObject] -> QueryObject: the kind column already says
        # that the port carries an abstract Value.
        if value_type.startswith("Value[") and value_type.endswith("]"):
            value_type = value_type[len("Value[") : -1]
    except Exception:  # Some ports cannot allocate out of context.
        value_type = "?"
    return (direction, str(int(port.get_index())), port.get_name(), "abstract", value_type)


def list_ports(system):
    """Returns a table of ``system``'s input and output ports as text.

    One row per port: direction, index, name, kind (vector or abstract), and
    the size of a vector port or the value type of an abstract one.
    """
    rows = [("direction", "index", "name", "kind", "size/type")]
    rows += [_port_row("input", system.get_input_port(i)) for i in range(system.num_input_ports())]
    rows += [
        _port_row("output", system.get_output_port(i)) for i in range(system.num_output_ports())
    ]
    widths = [max(len(row[k]) for row in rows) for k in range(len(rows[0]))]
    title = pretty_class_name(type(system))
    if system.get_name():
        title += f" '{system.get_name()}'"
    lines = [title]
    for row in rows:
        lines.append("  ".join(cell.ljust(width) for cell, width in zip(row, widths)).rstrip())
    if len(rows) == 1:
        lines.append("(no ports)")
    return "\n".join(lines)
