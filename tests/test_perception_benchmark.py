"""The perception benchmark's measures (`benchmarks/perception.py`, `perception/metrics.py`): the
metrics on known errors, and the benchmark on a small scene set (one settled cabinet scene,
noise-free and with the depth-noise model), its records checked against what they summarise.
No timings are checked."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from manipulation.perception.metrics import accuracy_auc, fraction_under

ROOT = Path(__file__).resolve().parents[1]


def _benchmark():
    spec = importlib.util.spec_from_file_location(
        "perception_benchmark", ROOT / "benchmarks/perception.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_fraction_under_and_the_accuracy_curve():
    assert fraction_under([0.01, 0.03, np.inf, np.nan]) == 0.25
    assert fraction_under([0.019999, 0.02]) == 0.5  # strictly under the threshold
    assert np.isnan(fraction_under([]))
    # The curve is 1/3 up to 5 cm and 2/3 from there to 10 cm: an area of half.
    assert accuracy_auc([0.0, 0.05, np.inf]) == pytest.approx(0.5, abs=1e-3)
    assert accuracy_auc([0.0, 0.0]) == pytest.approx(1.0)
    assert accuracy_auc([0.2, np.inf]) == 0.0
    # A uniform spread of errors over 0..10 cm has half the area.
    assert accuracy_auc(np.linspace(0, 0.1, 1001)) == pytest.approx(0.5, abs=2e-3)


@pytest.fixture(scope="module")
def looks():
    bench = _benchmark()
    scene = bench.make_scene("cabinet", bench.SEED0)
    return bench, scene, [bench.evaluate(scene, noise) for noise in (False, True)]


def test_the_scene_is_settled_with_objects_lying_any_way(looks):
    bench, scene, (clean, _) = looks
    assert len(clean["objects"]) >= 4
    assert {o["name"] for o in clean["objects"]} == {m.model for m in scene.scenario.manipulands}
    # The draw is the generator's: the same seed gives the same scene.
    again = bench.make_scene("cabinet", bench.SEED0)
    assert np.allclose(again.q, scene.q)


def test_the_summary_is_what_the_records_say(looks):
    bench, _, (clean, noisy) = looks
    for look in (clean, noisy):
        summary = bench.summarise([look])
        counted = [o for o in look["objects"] if o["visible"] >= bench.VISIBLE]
        detected = [o for o in counted if o["detected"]]
        assert summary["half_visible"] == len(counted) and summary["detected"] == len(detected)
        assert summary["recall"] == pytest.approx(len(detected) / len(counted))
        for stage in bench.STAGES:
            under = np.mean([o[stage]["adds"] < 0.02 for o in detected])
            assert summary[f"{stage}_adds_under_2cm"] == pytest.approx(under)
            for o in detected:
                # ADD-S never exceeds ADD (the closest point is at most the same point).
                assert o[stage]["adds"] <= o[stage]["add"] + 1e-12
    lines = bench.table({("cabinet", False): bench.summarise([clean])})
    assert any(line.startswith("| cabinet | off | 1 |") for line in lines)


def test_the_refinement_improves_on_the_estimator(looks):
    _, _, (clean, _) = looks
    detected = [o for o in clean["objects"] if o["detected"] and o["visible"] >= 0.5]
    assert detected
    better = [o["custom"]["adds"] < o["estimator"]["adds"] for o in detected]
    assert np.mean(better) >= 0.5
    assert np.median([o["custom"]["adds"] for o in detected]) < 0.02


def test_depth_noise_reaches_the_refinement_only(looks):
    _, _, (clean, noisy) = looks
    for a, b in zip(clean["objects"], noisy["objects"], strict=True):
        assert a["name"] == b["name"]
        # The estimator reads the colour image, which the depth noise leaves as it is.
        assert a["estimator"] == b["estimator"]
    changed = [
        a["default"]["adds"] != b["default"]["adds"]
        for a, b in zip(clean["objects"], noisy["objects"], strict=True)
        if a["detected"]
    ]
    assert any(changed)


def test_the_two_icps_agree_on_the_same_clouds(looks):
    _, _, (clean, _) = looks
    pairs = [o["icp"] for o in clean["objects"] if o.get("icp")]
    assert pairs
    assert np.median([p["difference_m"] for p in pairs]) < 0.002
    assert (
        np.median([p["production_adds"] for p in pairs])
        <= np.median([p["teaching_adds"] for p in pairs]) + 0.001
    )


def test_the_trimmed_icp_is_the_same_on_either_tree(looks):
    _, _, (clean, _) = looks
    pairs = [o["trimmed"] for o in clean["objects"] if o.get("trimmed")]
    assert pairs
    assert max(p["difference"] for p in pairs) < 1e-9
