"""The wheel: built from the working tree and installed outside the repository, it builds the
station and runs the pose estimator from its own package data (models, weights, scenarios).

The wheel is built from a copy of the working tree: building in place would write build/ and
*.egg-info into the checkout, and setuptools reuses build/lib, whose stale files would hide a
file missing from package data. The copy has every folder of the checkout (tests/, solutions/,
...), so the check that none of them gets into the wheel means something.
"""

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# Not part of the working tree a build would see: environments, caches, build output.
_NOT_COPIED = shutil.ignore_patterns(
    ".venv",
    ".git",
    "build",
    "dist",
    "*.egg-info",
    "__pycache__",
    ".pytest_cache",
    ".ipynb_checkpoints",
)
# What the library reads at run time, named explicitly (the listing test also takes every
# non-Python file of manipulation/ from the tree, so a new model file cannot be forgotten).
REQUIRED = [
    "manipulation/models/package.xml",
    "manipulation/models/iiwa/iiwa7.sdf",
    "manipulation/models/wsg/schunk_wsg_50.sdf",
    "manipulation/models/station/cabinet.sdf",
    "manipulation/models/station/bin.sdf",
    "manipulation/models/ycb/meshes/005_tomato_soup_can.png",
    "manipulation/station/scenarios/cabinet.scenario.yaml",
    "manipulation/station/scenarios/clutter_bins.scenario.yaml",
    "manipulation/station/setups/robot.dmd.yaml",
    "manipulation/planning/pddl/stowing_domain.pddl",
    "manipulation/planning/pddl/clutter_domain.pddl",
    "manipulation/perception/dope/weights.pt",
    "manipulation/perception/dope/weights_clutter_bins.pt",
    "autograder/inputs/station_images.npz",
]
# Secret (the reference outputs) or not library code (notebooks, tests, course tools).
FORBIDDEN = [
    "autograder/references/",
    "solutions/",
    "exercises/",
    "chapters/",
    "tests/",
    "course/",
    "benchmarks/",
    "scripts/",
]


def _pip(*args, cwd=None):
    subprocess.run(
        [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q", *args],
        check=True,
        cwd=cwd,
        timeout=300,
    )


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The project's wheel, built offline with the environment's setuptools."""
    root = tmp_path_factory.mktemp("wheel")
    shutil.copytree(REPO, root / "src", ignore=_NOT_COPIED, symlinks=True)
    _pip(
        "wheel",
        "--no-deps",
        "--no-build-isolation",
        "--no-index",
        "-w",
        str(root / "dist"),
        str(root / "src"),
    )
    (found,) = (root / "dist").glob("manipulation-*.whl")
    return found


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    """The wheel installed into a folder of its own (its dependencies are the environment's)."""
    target = tmp_path_factory.mktemp("installed") / "site"
    _pip("install", "--no-deps", "--no-index", "--target", str(target), str(wheel))
    return target


def _tree_data_files() -> list[str]:
    """The checkout's files under manipulation/ that are not Python or docs, plus the
    autograder's public inputs: all of them must ship."""
    files = [
        p
        for p in (REPO / "manipulation").rglob("*")
        if p.is_file()
        and p.suffix not in (".py", ".pyc", ".md")
        and not {"__pycache__", ".ipynb_checkpoints"} & set(p.parts)
    ]
    files += (REPO / "autograder" / "inputs").glob("*.npz")
    return sorted(p.relative_to(REPO).as_posix() for p in files)


def test_wheel_has_the_package_data_and_nothing_secret(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    tree = _tree_data_files()
    assert len(tree) > 40  # the tree's models, meshes, scenarios, weights, inputs
    missing = sorted(set(REQUIRED + tree) - names)
    assert not missing, f"not in the wheel (add them to package-data in pyproject.toml): {missing}"
    modules = sorted(
        p.relative_to(REPO).as_posix()
        for package in ("manipulation", "autograder")
        for p in (REPO / package).rglob("*.py")
        if "__pycache__" not in p.parts
    )
    assert not set(modules) - names, sorted(set(modules) - names)
    leaked = sorted(n for n in names if n.startswith(tuple(FORBIDDEN)) or "__pycache__" in n)
    assert not leaked, leaked
    tops = {n.split("/", 1)[0] for n in names}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"manipulation", "autograder"}


# Run in a fresh interpreter from the installed wheel; prints what the test checks, as JSON.
_RUN = r"""
import json, sys
import numpy as np
import autograder, manipulation
from autograder.exercises import all_exercises
from manipulation.models import models_dir
from manipulation.perception.dope import ESTIMATOR_CAMERA, MakeDopePoseEstimator, weights_for_setup
from manipulation.planning import strips
from manipulation.station import LoadScenario, MakeManipulationStation

out = {"files": [manipulation.__file__, autograder.__file__, models_dir()], "scenarios": {}}
for setup in ("cabinet", "clutter_bins"):
    station = MakeManipulationStation(LoadScenario(filename=setup))
    context = station.CreateDefaultContext()
    rgb = station.GetOutputPort(f"camera_{ESTIMATOR_CAMERA}_rgb_image").Eval(context)
    estimator = MakeDopePoseEstimator(station)
    estimator_context = estimator.CreateDefaultContext()
    estimator.GetInputPort("rgb_image").FixValue(estimator_context, rgb)
    bundle = estimator.GetOutputPort("pose_bundle").Eval(estimator_context)
    plant = station.plant()
    plant_context = plant.GetMyContextFromRoot(context)
    bodies = station.manipuland_bodies()
    out["scenarios"][setup] = {
        "weights": str(weights_for_setup(setup)),
        "errors": {name: float(np.linalg.norm(X_WO.translation() - plant.EvalBodyPoseInWorld(
            plant_context, bodies[name]).translation())) for name, X_WO in bundle.items()}}
out["plans"] = [len(strips.solve(strips.STOWING_DOMAIN, strips.STOWING_PROBLEM)),
                len(strips.solve(strips.CLUTTER_DOMAIN, strips.CLUTTER_PROBLEM))]
out["inputs"] = {name: len(e.inputs()) for name, e in all_exercises().items()}
out["files"] += [m.__file__ for name, m in sys.modules.items()
                 if name.split(".")[0] in ("manipulation", "autograder")
                 and getattr(m, "__file__", None)]
print(json.dumps(out))
"""


def test_installed_wheel_builds_the_station_and_runs_the_pose_estimator(installed, tmp_path):
    """Outside the repository (working directory and PYTHONPATH), so that `manipulation` and
    every file it reads come from the installed wheel, not the checkout's editable install."""
    env = dict(os.environ, PYTHONPATH=str(installed))
    result = subprocess.run(
        [sys.executable, "-c", _RUN],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-4000:]
    out = json.loads(result.stdout.strip().splitlines()[-1])
    outside = [f for f in out["files"] if not Path(f).resolve().is_relative_to(installed.resolve())]
    assert not outside, f"loaded from outside the installed wheel: {outside}"

    cabinet = out["scenarios"]["cabinet"]
    assert Path(cabinet["weights"]).is_relative_to(installed)
    # The cabinet scenario's six objects stand in view of the estimator's camera.
    close = [n for n, e in cabinet["errors"].items() if e < 0.08]
    assert len(close) >= 4, cabinet["errors"]
    # The clutter scenario's objects start in the air above the bin, piled: some are found.
    bins = out["scenarios"]["clutter_bins"]
    assert Path(bins["weights"]).name == "weights_clutter_bins.pt"
    assert any(e < 0.08 for e in bins["errors"].values()), bins["errors"]
    assert all(n > 0 for n in out["plans"]), out["plans"]
    assert out["inputs"] and all(n > 0 for n in out["inputs"].values()), out["inputs"]
