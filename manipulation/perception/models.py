"""Model point clouds of the YCB objects, for segmentation and ICP.

`model_point_cloud(name)` samples points uniformly over the surface of the object's own visual
mesh (`manipulation/models/ycb/meshes/<name>.obj`: the very surface the cameras render),
expressed in the object's body frame M (the SDF's link frame; the mesh is placed by the
SDF's `<visual><pose>`, when it has one). The same name, size and seed give the same points.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
from pydrake.geometry import Mesh, Role, SceneGraph
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from manipulation.models import YCB_OBJECTS, add_package_paths, models_dir, ycb_url


def _sdf_path(model_name: str) -> Path:
    if model_name not in YCB_OBJECTS:
        raise KeyError(f"unknown object '{model_name}'; the objects are {sorted(YCB_OBJECTS)}")
    return Path(models_dir()) / "ycb" / f"{model_name}.sdf"


def _visual_mesh(model_name: str) -> tuple[Path, RigidTransform]:
    """The OBJ file of the model's (single) visual mesh, and X_MV, its pose in the body frame,
    as Drake's parser reads them from the SDF."""
    _sdf_path(model_name)  # a clear error for an unknown object
    plant = MultibodyPlant(0.0)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    parser = Parser(plant)
    add_package_paths(parser)
    (instance,) = parser.AddModelsFromUrl(ycb_url(model_name))
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    (body_index,) = plant.GetBodyIndices(instance)
    frame_id = plant.GetBodyFrameIdOrThrow(body_index)
    for geometry_id in inspector.GetGeometries(frame_id, Role.kIllustration):
        shape = inspector.GetShape(geometry_id)
        if isinstance(shape, Mesh):
            return Path(shape.source().path()), inspector.GetPoseInFrame(geometry_id)
    raise ValueError(f"{model_name} has no visual mesh to sample")


@functools.lru_cache(maxsize=None)
def model_mesh(model_name: str) -> tuple[np.ndarray, np.ndarray]:
    """The visual mesh in the body frame: vertices p_MV (3, V) and triangles (T, 3) of vertex
    indices (polygons are fanned into triangles)."""
    path, X_MV = _visual_mesh(model_name)
    vertices, triangles = [], []
    for line in path.read_text().splitlines():
        words = line.split()
        if not words:
            continue
        if words[0] == "v":
            vertices.append([float(w) for w in words[1:4]])
        elif words[0] == "f":
            # "f 1/1/1 2/2/2 3/3/3": the first number of each is the (1-based) vertex index.
            ids = [int(w.split("/")[0]) for w in words[1:]]
            ids = [i - 1 if i > 0 else len(vertices) + i for i in ids]
            triangles += [(ids[0], ids[k], ids[k + 1]) for k in range(1, len(ids) - 1)]
    p_MV = X_MV @ np.array(vertices).T
    p_MV.flags.writeable = False
    triangles = np.array(triangles, dtype=int)
    triangles.flags.writeable = False
    return p_MV, triangles


def model_point_cloud(model_name: str, num_points: int = 2000, seed: int = 0) -> np.ndarray:
    """`num_points` points (3, N) drawn uniformly over the surface of `model_name`'s visual
    mesh, in the object's body frame M: each point falls in a triangle with probability
    proportional to its area, then uniformly inside it. Deterministic in `seed`."""
    p_MV, triangles = model_mesh(model_name)
    a, b, c = (p_MV[:, triangles[:, k]] for k in range(3))
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a, axis=0), axis=0)
    rng = np.random.default_rng(seed)
    which = rng.choice(len(areas), size=num_points, p=areas / areas.sum())
    # Uniform in a triangle: fold the unit square's upper half back onto the lower one.
    u, v = rng.uniform(size=(2, num_points))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    a, b, c = a[:, which], b[:, which], c[:, which]
    return a + u * (b - a) + v * (c - a)


def model_extent(model_name: str) -> float:
    """The object's largest dimension (m): the longest side of its mesh's bounding box."""
    p_MV, _ = model_mesh(model_name)
    return float(np.max(p_MV.max(axis=1) - p_MV.min(axis=1)))
