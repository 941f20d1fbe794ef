"""The course's own robot and scene models, authored here from published numbers.

Drake's wheel does not ship the iiwa, the WSG or the YCB objects (it downloads
them on first use), so every model the station loads lives in this directory
and nothing reaches the network at run time.  The numbers come from
``docs/facts.md`` (KUKA / Schunk / YCB / 6.881 station); none of the files is a
copy of a public model file.

The directory is a ROS-format-2 package named ``manipulation`` (see
``package.xml``); after :func:`add_package_paths` a Drake ``Parser`` resolves
its ``package://manipulation/...`` URLs (the table above ``IIWA7_URL`` lists
the models).  No file welds anything to the world; the station does that.

The YCB SDFs, meshes and textures are written by ``python -m
manipulation.models.generate_ycb`` (deterministic), from ``YCB_OBJECTS``
below, which is the single source of the YCB sizes and masses for all code and
tests.
"""

import os

PACKAGE_NAME = "manipulation"

_MODELS_DIR = os.path.dirname(os.path.abspath(__file__))


def models_dir():
    """Returns the absolute path of this directory (the package root)."""
    return _MODELS_DIR


def package_xml():
    """Returns the absolute path of this directory's ``package.xml``."""
    return os.path.join(_MODELS_DIR, "package.xml")


def add_package_paths(parser):
    """Registers the ``manipulation`` package with ``parser``'s PackageMap.

    Afterwards ``package://manipulation/...`` URLs resolve to this directory.
    Calling it again on the same parser is a no-op.
    """
    package_map = parser.package_map()
    if package_map.Contains(PACKAGE_NAME):
        existing = os.path.realpath(package_map.GetPath(PACKAGE_NAME))
        if existing == os.path.realpath(_MODELS_DIR):
            return
    package_map.AddPackageXml(package_xml())


def model_url(subdir, filename):
    """Returns ``package://manipulation/<subdir>/<filename>``."""
    return f"package://{PACKAGE_NAME}/{subdir}/{filename}"


# The models, by URL (links / joints):
#
# package://manipulation/iiwa/iiwa7.sdf         iiwa7: links iiwa_link_0 .. iiwa_link_7,
#                                               revolute joints iiwa_joint_1 .. iiwa_joint_7,
#                                               frame iiwa_link_ee (flange face)
# package://manipulation/wsg/schunk_wsg_50.sdf  schunk_wsg_50: links body, left_finger,
#                                               right_finger; prismatic
#                                               left_finger_sliding_joint,
#                                               right_finger_sliding_joint; frame grasp_frame
# package://manipulation/station/table.sdf      table: link table_top
# package://manipulation/station/cabinet.sdf    cabinet: links cabinet_body, left_door,
#                                               right_door; left_door_hinge,
#                                               right_door_hinge
# package://manipulation/station/bin.sdf        bin: link bin_base, frame bin_front_top_center
# package://manipulation/ycb/<name>.sdf         one link each, see YCB_OBJECTS
IIWA7_URL = model_url("iiwa", "iiwa7.sdf")
WSG_URL = model_url("wsg", "schunk_wsg_50.sdf")
TABLE_URL = model_url("station", "table.sdf")
CABINET_URL = model_url("station", "cabinet.sdf")
BIN_URL = model_url("station", "bin.sdf")


# The six YCB objects of the thesis.  ``dims`` are the PUBLISHED sizes of the
# YCB set (Calli et al. 2015; docs/facts.md 3a) in metres, written along the
# model's own x, y, z axes (the axes Drake's YCB SDFs use):
#   boxes 003, 004, 006: +x to the left when facing the front label (smaller
#     side), +y toward the bottom (longest side), +z out of the front label;
#   009 and 010: +x left (larger side), +y toward the bottom, +z front;
#   005: cylinder whose axis is +y (toward the bottom); dims = (D, h, D).
# The origin is the centre of the bounding box.  ``mass`` is in kg.  ``body``
# is the SDF link name; ``shape`` names the generated solid.
YCB_OBJECTS = {
    "003_cracker_box": {
        "dims": (0.158, 0.210, 0.060),
        "mass": 0.411,
        "body": "base_link_cracker",
        "shape": "box",
    },
    "004_sugar_box": {
        "dims": (0.089, 0.175, 0.038),
        "mass": 0.514,
        "body": "base_link_sugar",
        "shape": "box",
    },
    "005_tomato_soup_can": {
        "dims": (0.066, 0.101, 0.066),
        "mass": 0.349,
        "body": "base_link_soup",
        "shape": "cylinder",
    },
    "006_mustard_bottle": {
        "dims": (0.085, 0.175, 0.050),
        "mass": 0.603,
        "body": "base_link_mustard",
        "shape": "bottle",
    },
    "009_gelatin_box": {
        "dims": (0.085, 0.073, 0.028),
        "mass": 0.097,
        "body": "base_link_gelatin",
        "shape": "box",
    },
    "010_potted_meat_can": {
        "dims": (0.097, 0.082, 0.050),
        "mass": 0.370,
        "body": "base_link_meat",
        "shape": "box",
    },
}


def ycb_url(name):
    """Returns the package URL of the YCB object ``name`` (e.g.
    ``"003_cracker_box"``)."""
    if name not in YCB_OBJECTS:
        raise KeyError(f"unknown YCB object {name!r}; known: {sorted(YCB_OBJECTS)}")
    return model_url("ycb", f"{name}.sdf")
