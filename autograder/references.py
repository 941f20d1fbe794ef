"""`python -m autograder references [--check] [--exercise NAME] [--inputs]`.

Regenerates each exercise's stored reference outputs, `autograder/references/<exercise>.npz`:
the exercise's probe run on its reference implementation (Drake's System for the perception
exercises) over the stored seeded inputs, reduced to what the checks compare with. With
`--inputs` it first re-renders the inputs (`autograder/inputs/*.npz`), which only a change of
scenes or models calls for. `--check` writes nothing and reports every array that would change;
the test suite runs it, so a Drake upgrade that moves a reference output fails a test instead of
silently moving every student's grade.

Files are written with fixed zip timestamps, so regenerating unchanged references leaves the
bytes unchanged.
"""

from __future__ import annotations

import io
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from autograder import paths
from autograder.exercises import all_exercises, get


def npz_bytes(arrays: dict) -> bytes:
    """A compressed .npz of `arrays`, in sorted key order, with fixed timestamps."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for key in sorted(arrays):
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(2019, 6, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            data = io.BytesIO()
            np.lib.format.write_array(data, np.asarray(arrays[key]), allow_pickle=False)
            z.writestr(info, data.getvalue())
    return buf.getvalue()


def load_npz(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


# Floats that differ by no more than this (relative, and absolute near 0) are the same: numpy
# and Eigen take other SIMD code paths on another CPU, and move the last bits of a result
# (measured: at most 1e-15 between two x86 machines), while a change of Drake or of a scene
# moves a reference by far more.
FLOAT_RTOL = 1e-10
FLOAT_ATOL = 1e-12


def differences(old: dict, new: dict) -> list[str]:
    """What differs between two sets of arrays: keys, dtypes, shapes, and values (exactly, but
    floats to FLOAT_RTOL / FLOAT_ATOL)."""
    out = []
    for key in sorted(set(old) | set(new)):
        if key not in old:
            out.append(f"{key}: new")
        elif key not in new:
            out.append(f"{key}: gone")
        else:
            a, b = old[key], new[key]
            if a.dtype != b.dtype or a.shape != b.shape:
                out.append(f"{key}: {a.dtype}{a.shape} -> {b.dtype}{b.shape}")
            elif a.dtype.kind in "fc":
                if not np.allclose(a, b, rtol=FLOAT_RTOL, atol=FLOAT_ATOL, equal_nan=True):
                    out.append(f"{key}: values differ")
            elif not np.array_equal(a, b):
                out.append(f"{key}: values differ")
    return out


def make_references(exercise) -> dict:
    from autograder.selfcheck import probe_reference

    with tempfile.TemporaryDirectory(prefix="references-") as tmp:
        outputs = probe_reference(exercise, Path(tmp))
        bad = {k: v for k, v in outputs.probe["steps"].items() if v["status"] != "ok"}
        if bad:
            raise RuntimeError(f"the reference implementation failed on {exercise.name}: {bad}")
        return exercise.reduce(outputs)


def run(check: bool = False, names=None, inputs: bool = False, out=print) -> int:
    """Regenerates (or with `check`, compares); returns the number of differing files."""
    exercises = [get(n) for n in names] if names else list(all_exercises().values())
    changed = 0
    if inputs:
        sets = {}
        for exercise in exercises:
            sets.update(exercise.make_input_sets())
        for name, make in sets.items():
            changed += _write(paths.INPUTS / f"{name}.npz", make(), check, out)
    for exercise in exercises:
        changed += _write(
            paths.REFERENCES / f"{exercise.slug}.npz", make_references(exercise), check, out
        )
    return changed


def _write(path: Path, arrays: dict, check: bool, out) -> int:
    data = npz_bytes(arrays)
    if path.exists() and path.read_bytes() == data:
        out(f"{path.relative_to(paths.ROOT)}: unchanged")
        return 0
    diff = differences(load_npz(path), arrays) if path.exists() else ["missing"]
    if not diff:
        # Only the last bits of some floats (another CPU): the stored file stays as it is.
        out(f"{path.relative_to(paths.ROOT)}: unchanged (to within rounding)")
        return 0
    if check:
        out(f"{path.relative_to(paths.ROOT)}: differs: " + "; ".join(diff[:10]))
        return 1
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    out(f"{path.relative_to(paths.ROOT)}: written ({len(data) // 1024} KB)")
    return 1
