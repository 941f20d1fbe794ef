"""The Exercise interface, and the data path between the sandboxed probe and the grader.

An exercise is one module in `autograder/exercises/` that defines `EXERCISE`, an instance of a
subclass of `Exercise`. Its methods run in three places:

- in the grader (parent) process, which never imports student code: `grade` compares the
  probe's raw outputs with the stored references and returns `CheckResult`s;
- in the sandboxed kernel, after the student's notebook ran: `probe` takes the student's System
  (or function), builds it, lists its ports, wires it into the reference diagram, runs the seeded
  scenarios and saves the raw outputs (numbers only) through a `ProbeReport`;
- in `python -m autograder references` (trusted): `make_input_sets` renders the seeded inputs,
  `reference` names the reference implementation, whose probe outputs `reduce` turns into the
  compact stored references.

The probe writes `probe.json` (what it found, each step's status and error) and one `.npz` per
step; `Outputs` reads them back in the parent without trusting them: no symlinks, no pickles,
bounded sizes, numeric dtypes only, and every array is validated by the exercise before use.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import io
import json
import os
import signal
import stat
import sys
import tempfile
import time
import traceback
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autograder import paths
from autograder.results import CheckResult

MAX_PROBE_JSON = 1 << 20  # bytes
# Students' variants' inputs made in this process, {(exercise, student): arrays}: a grade reads
# them for the sandbox, for the references and for the checks, and some are rendered scenes.
_variant_inputs: dict[tuple[str, str], dict] = {}
MAX_OUTPUT_BYTES = 256 << 20  # all of a submission's .npz files together
MAX_MESSAGE = 1500  # characters of one error message kept


@dataclass(frozen=True)
class CheckSpec:
    """A check, declared before anything runs (so a batch knows its CSV columns)."""

    name: str
    weight: float
    description: str
    visibility: str = "visible"


class Exercise:
    """Base class of an exercise; see the module docstring. Subclasses set the class attributes
    and implement `make_input_sets`, `reference`, `probe`, `reduce` and `grade`."""

    name = ""  # "perception/depth_to_point_cloud" (= notebook path, no suffix)
    title = ""
    student_object = ""  # the name the probe takes out of the notebook's namespace
    kind = "system"  # "system": a LeafSystem subclass; "function": a function
    # Implementations the student's must not be or use (dotted names), e.g. the Drake class
    # that the exercise asks the student to write.
    forbidden = ()
    checks: tuple[CheckSpec, ...] = ()
    input_sets: tuple[str, ...] = ()  # files in autograder/inputs/ (without .npz)
    todo = ""  # what an unmodified exercise is missing, in one sentence
    signature = ""  # how the probe calls or constructs the student's object
    notebook_timeout = 300.0  # s, for all of the notebook's cells together
    cell_timeout = 120.0  # s, for one cell
    probe_timeout = 30.0  # s, for each probe step (one scenario)

    # --- metadata ------------------------------------------------------------------------------
    @property
    def notebook(self) -> str:
        return f"{self.name}.ipynb"

    @property
    def slug(self) -> str:
        return self.name.replace("/", "__")

    @property
    def max_score(self) -> float:
        return sum(c.weight for c in self.checks)

    def spec(self, name: str) -> CheckSpec:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def result(
        self, name: str, fraction: float, feedback: str, measure: dict | None = None
    ) -> CheckResult:
        """The CheckResult of check `name` with `fraction` (0..1) of its weight (`measure`: a
        leaderboard's {"name", "value", "order"}, see CheckResult)."""
        spec = self.spec(name)
        return CheckResult(
            name,
            spec.weight,
            spec.weight * float(np.clip(fraction, 0, 1)),
            feedback,
            spec.visibility,
            measure,
        )

    def zero(self, feedback: str) -> list[CheckResult]:
        return [self.result(c.name, 0.0, feedback) for c in self.checks]

    # --- inputs and references -----------------------------------------------------------------
    # Whether making this exercise's inputs takes minutes (simulated scenes): the suite then
    # checks its references on the stored inputs only, and `python -m autograder references
    # --check --inputs --exercise NAME` checks the inputs themselves.
    costly_inputs = False

    def make_input_sets(self) -> dict:
        """{input set name: function returning its arrays}; the sets this exercise introduces."""
        return {}

    # --- per-student variants ------------------------------------------------------------------
    # An exercise that `varies` draws its seeded scenes per student: `with_variant(id)` is the
    # exercise for that student, whose `inputs()` hold the student's own scenes (`variant_inputs`)
    # and whose `load_references()` are computed from the reference implementation on them, in
    # the grader (trusted), and cached beside the stored references, out of the sandbox's reach.
    # The variant's seed is drawn from the exercise's secret seed and the id, so only the grader
    # can make it; the same id always gives the same scenes.
    varies = False
    # A variant whose scenes are rendered or simulated is made in a child process (inputs and
    # references both), which then exits: a grader that rendered a 640 x 480 scene would keep
    # the renderer's memory while the student's kernel runs (on Gradescope, one container).
    heavy_variant = False
    variant: str | None = None
    variant_note = ""  # what varies per student, and what does not (for the instructor)
    _inputs_file: Path | None = None  # in the sandbox: the variant's inputs, from the grader

    def with_variant(self, student: str | None) -> "Exercise":
        """This exercise for `student` (an id: a Gradescope user id, a roster's), or itself when
        it has no variants or `student` is None."""
        if student is None or not self.varies:
            return self
        student = str(student).strip()
        if not student or len(student) > 200 or not student.isprintable():
            raise ValueError(
                f"a student id is a short line of printable text, got {student[:50]!r}"
            )
        other = copy.copy(self)
        other.variant = student
        return other

    def with_inputs_file(self, path) -> "Exercise":
        """This exercise reading its inputs from `path` (the sandbox's copy of a variant's)."""
        other = copy.copy(self)
        other._inputs_file = Path(path)
        return other

    def variant_seed(self, secret: int) -> int:
        """The seed of this exercise's variant for its student, from the exercise's `secret`."""
        digest = hashlib.sha256(f"{secret}:{self.name}:{self.variant}".encode()).digest()
        return int.from_bytes(digest[:8], "little") >> 2

    def variant_inputs(self) -> dict[str, np.ndarray]:
        """The arrays of this variant's inputs that differ from the stored input sets (trusted:
        it reads the secret seed); an exercise that `varies` implements it."""
        raise NotImplementedError

    def inputs(self) -> dict[str, np.ndarray]:
        if self._inputs_file is not None:
            with np.load(self._inputs_file, allow_pickle=False) as f:
                return {k: f[k] for k in f.files}
        arrays = {}
        for name in self.input_sets:
            with np.load(paths.INPUTS / f"{name}.npz", allow_pickle=False) as f:
                arrays.update({k: f[k] for k in f.files})
        if self.variant is not None:
            key = (self.name, self.variant)
            if key not in _variant_inputs:
                while len(_variant_inputs) >= 4:  # a batch grades one student after another
                    _variant_inputs.pop(next(iter(_variant_inputs)))
                if self.heavy_variant:
                    _variant_inputs[key] = self._make_variant_elsewhere()
                else:
                    _variant_inputs[key] = self.variant_inputs()
            arrays.update(_variant_inputs[key])
        return arrays

    def reference(self):
        raise NotImplementedError

    def variant_file(self) -> Path:
        """Where this variant's references are cached (beside the stored references, which the
        sandbox cannot read). The name holds the digests of the exercise's module and of its
        stored references, so that a cache made before either changed is never read."""
        import inspect

        h = hashlib.sha256(f"{self.name}:{self.variant}".encode())
        for source in (
            Path(inspect.getsourcefile(type(self))),
            paths.REFERENCES / f"{self.slug}.npz",
        ):
            h.update(source.read_bytes() if source.exists() else b"-")
        digest = h.hexdigest()[:20]
        return paths.REFERENCES / "variants" / f"{self.slug}--{digest}.npz"

    def load_references(self) -> dict[str, np.ndarray]:
        if self.variant is None:
            with np.load(paths.REFERENCES / f"{self.slug}.npz", allow_pickle=False) as f:
                return {k: f[k] for k in f.files}
        path = self.variant_file()
        if not path.exists() and self.heavy_variant:
            self._make_variant_elsewhere()
        if not path.exists():
            from autograder.references import make_references, npz_bytes

            data = npz_bytes(make_references(self))
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            tmp.write_bytes(data)
            tmp.replace(path)
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}

    def _make_variant_elsewhere(self) -> dict:
        """This variant's inputs, made in a child process that also caches its references."""
        import subprocess

        with tempfile.TemporaryDirectory(prefix="variant-") as tmp:
            out = Path(tmp) / "inputs.npz"
            code = (
                "import sys; from autograder.exercise import _make_variant; "
                "_make_variant(*sys.argv[1:])"
            )
            done = subprocess.run(
                [sys.executable, "-c", code, self.name, str(self.variant), str(out)],
                cwd=paths.ROOT,
                capture_output=True,
                text=True,
            )
            if done.returncode != 0 or not out.exists():
                raise RuntimeError(
                    f"making {self.name}'s variant for student {self.variant!r} failed "
                    f"(exit status {done.returncode}): {done.stderr[-2000:]}"
                )
            with np.load(out, allow_pickle=False) as f:
                return {k: f[k] for k in f.files}

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs: dict, report: "ProbeReport") -> None:
        raise NotImplementedError

    # --- parent side ---------------------------------------------------------------------------
    def reduce(self, outputs: "Outputs") -> dict[str, np.ndarray]:
        raise NotImplementedError

    def grade(self, outputs: "Outputs", refs: dict, inputs: dict) -> list[CheckResult]:
        raise NotImplementedError

    def grade_all(
        self, outputs: "Outputs", refs: dict, inputs: dict
    ) -> tuple[list[CheckResult], list[str]]:
        """The checks, after the gates every exercise shares: the probe ran and found the
        student's object, it is implemented, and it is the student's own. Returns the checks
        (exactly the declared ones, scores clamped) and notebook-level messages."""
        probe = outputs.probe
        kind = {"system": "System", "behaviour": "behaviour"}.get(self.kind, "function")
        what = f"{kind} `{self.student_object}`"
        if probe is None:
            return self.zero(
                f"Not graded: the grader could not take your {what} out of the "
                "notebook (see the messages above)."
            ), []
        gate = probe.get("gate")
        if gate == "missing":
            msg = (
                f"Your notebook defines no {what}. Did you delete or rename the cell that "
                f"defines it? Keep the name `{self.student_object}`; if the cell is gone, "
                "copy your code into a fresh copy of the exercise."
            )
            return self.zero("Not graded (see the message above)."), [msg]
        if gate == "not_implemented":
            msg = (
                f"{self.student_object} is not implemented yet: {self.todo} "
                f"(it raised: {probe.get('gate_detail', '')})"
            )
            return self.zero(f"Not graded: {self.student_object} is not implemented yet."), [msg]
        if gate == "wrong_kind":
            msg = (
                f"`{self.student_object}` is not what the exercise asks for: "
                f"{probe.get('gate_detail', '')}"
            )
            return self.zero("Not graded (see the message above)."), [msg]
        if gate == "forbidden":
            msg = (
                f"Your {self.student_object} uses the reference implementation "
                f"({probe.get('gate_detail', '')}). The exercise is to write it yourself; "
                "no check is scored until it does not."
            )
            return self.zero("Not graded (see the message above)."), [msg]
        messages = []
        for name, step in (probe.get("steps") or {}).items():
            error = str(step.get("error", "")) if isinstance(step, dict) else ""
            if (
                name.startswith("construct")
                and error.startswith("TypeError")
                and "argument" in error
                and self.signature
            ):
                messages.append(
                    f"Constructing {self.student_object} failed ({error[:300]}); "
                    f"keep the constructor's signature: {self.signature}."
                )
                break
        checks = self.grade(outputs, refs, inputs)
        by_name = {c.name: c for c in checks}
        out = []
        for spec in self.checks:  # exactly the declared checks, in order, whatever grade did
            c = by_name.get(spec.name)
            out.append(c if c is not None else self.result(spec.name, 0.0, "not graded"))
        return out, messages


def _make_variant(name: str, student: str, inputs_path: str) -> None:
    """In a child process: the variant's inputs, written to `inputs_path`, and its references,
    cached (see Exercise.heavy_variant)."""
    from autograder.exercises import get
    from autograder.references import npz_bytes

    exercise = get(name).with_variant(student)
    _variant_inputs[(exercise.name, exercise.variant)] = arrays = exercise.variant_inputs()
    exercise.heavy_variant = False  # here: made in this process
    exercise.load_references()
    Path(inputs_path).write_bytes(npz_bytes(arrays))


# --- The probe's report (kernel side) -----------------------------------------------------------


class ProbeTimeout(BaseException):
    """A probe step ran out of time (BaseException, so `except Exception` does not swallow it)."""


@contextlib.contextmanager
def time_limit(seconds: float):
    """Raises ProbeTimeout in the main thread after `seconds` (and again every second after,
    in case student code catches it). Outside the main thread it does not limit."""
    import threading

    if threading.current_thread() is not threading.main_thread() or not seconds:
        yield
        return

    def on_alarm(signum, frame):
        raise ProbeTimeout(f"did not finish within {seconds:g} s")

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds, 1.0)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def describe_exception(e: BaseException) -> str:
    """`Type: message`, and where in the student's code it happened (the innermost frame that
    is not the grader's, Drake's or numpy's)."""
    text = f"{type(e).__name__}: {e}"
    frames = traceback.extract_tb(e.__traceback__)
    mine = [f for f in frames if not _library_file(f.filename)]
    if mine:
        f = mine[-1]
        where = f"line {f.lineno}" + (f" ({f.line.strip()})" if f.line else "")
        if f.name and f.name != "<module>":
            where = f"in {f.name}, {where}"
        text += f" [{where}]"
    return text[:MAX_MESSAGE]


def _library_file(filename: str) -> bool:
    return (
        filename.startswith(str(paths.PACKAGE))
        or "site-packages" in filename
        or filename.startswith(sys.prefix)
        or filename.startswith(sys.base_prefix)
    )


class ProbeReport:
    """What the probe found and computed, written to `out_dir` as it goes (so a probe killed
    half-way still leaves the finished steps for partial credit)."""

    def __init__(self, out_dir: str | os.PathLike, exercise: str):
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.data = {"exercise": exercise, "gate": None, "gate_detail": "", "info": {}, "steps": {}}
        self.timed_out = False
        self.flush()

    def gate(self, kind: str, detail: str = "") -> None:
        self.data["gate"], self.data["gate_detail"] = kind, detail[:MAX_MESSAGE]
        self.flush()

    def info(self, key: str, value) -> None:
        self.data["info"][key] = value
        self.flush()

    def step(self, name: str, fn, timeout: float, gate_on_not_implemented: bool = False):
        """Runs `fn()` with a time limit; records ok / error / timeout. Returns its result, or
        None if it failed. With `gate_on_not_implemented`, a NotImplementedError (the stub of
        an unmodified exercise) closes the gate: nothing is graded."""
        t = time.monotonic()
        record = {"status": "ok", "error": "", "seconds": 0.0}
        if self.timed_out:
            # One step that ran out of time is enough: the rest are not run, so that a
            # System that hangs costs one time limit, not one per scenario.
            self.data["steps"][name] = {
                "status": "timeout",
                "seconds": 0.0,
                "error": "not run: an earlier step ran out of time",
            }
            self.flush()
            return None
        self.data["steps"][name] = dict(record, status="running")
        self.flush()
        result = None
        try:
            with time_limit(timeout):
                result = fn()
        except ProbeTimeout:
            record.update(status="timeout", error=f"did not finish within {timeout:g} s")
            self.timed_out = True
        except KeyboardInterrupt:
            record.update(status="timeout", error="interrupted")
            self.timed_out = True
        except SystemExit as e:
            record.update(status="error", error=f"called exit({e.code!r})")
        except BaseException as e:  # noqa: BLE001 - student code may raise anything
            record.update(status="error", error=describe_exception(e))
            if (
                gate_on_not_implemented
                and isinstance(e, NotImplementedError)
                and not self.data["gate"]
            ):
                self.gate("not_implemented", describe_exception(e))
        record["seconds"] = round(time.monotonic() - t, 3)
        self.data["steps"][name] = record
        self.flush()
        return result

    def save(self, name: str, arrays: dict[str, np.ndarray]) -> None:
        """Saves one step's raw outputs as `{name}.npz` (atomically)."""
        fd, tmp = tempfile.mkstemp(dir=self.dir, prefix=f".{name}.", suffix=".npz")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **{k: np.asarray(v) for k, v in arrays.items()})
        os.replace(tmp, self.dir / f"{name}.npz")

    def flush(self) -> None:
        fd, tmp = tempfile.mkstemp(dir=self.dir, prefix=".probe.", suffix=".json")
        with os.fdopen(fd, "w") as f:
            json.dump(self.data, f)
        os.replace(tmp, self.dir / "probe.json")


# --- Reading the probe's outputs (parent side) --------------------------------------------------


class OutputError(Exception):
    """An output file that is missing, malformed or not what the grader asked for."""


def read_untrusted(path: Path, max_bytes: int, owner: int | None) -> bytes:
    """The bytes of a regular file the sandbox wrote; never follows a symlink, never reads a
    file the sandbox's user does not own (a hard link to someone else's file), never reads more
    than `max_bytes`."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except FileNotFoundError:
        raise OutputError("missing") from None
    except OSError as e:
        raise OutputError(f"cannot open ({e.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise OutputError("not a regular file")
        if owner is not None and st.st_uid != owner:
            raise OutputError("not written by the sandbox")
        if st.st_size > max_bytes:
            raise OutputError(f"too large ({st.st_size} bytes)")
        with os.fdopen(os.dup(fd), "rb") as f:
            return f.read(max_bytes + 1)[:max_bytes]
    finally:
        os.close(fd)


class Outputs:
    """The probe's outputs in `out_dir`, read defensively (see `read_untrusted`)."""

    def __init__(self, out_dir: str | os.PathLike, owner: int | None = None):
        self.dir = Path(out_dir)
        self.owner = owner
        self.budget = MAX_OUTPUT_BYTES
        self._arrays = {}
        self.problem = ""
        try:
            data = json.loads(read_untrusted(self.dir / "probe.json", MAX_PROBE_JSON, owner))
            if not isinstance(data, dict) or not isinstance(data.get("steps"), dict):
                raise OutputError("malformed")
            self.probe = data
        except (OutputError, ValueError, UnicodeDecodeError) as e:
            self.probe = None
            self.problem = f"probe.json: {e}"

    def step(self, name: str) -> dict:
        """{'status': 'ok' | 'error' | 'timeout' | 'missing', 'error': str} of a probe step."""
        s = (self.probe or {}).get("steps", {}).get(name)
        if not isinstance(s, dict):
            return {"status": "missing", "error": "the probe did not get to it"}
        status = s.get("status") if s.get("status") in ("ok", "error", "timeout") else "missing"
        if status == "missing" and s.get("status") == "running":
            return {"status": "timeout", "error": "it was still running when the sandbox ended"}
        return {"status": status, "error": str(s.get("error", ""))[:MAX_MESSAGE]}

    def info(self, key: str, default=None):
        return (self.probe or {}).get("info", {}).get(key, default)

    def arrays(self, name: str) -> dict[str, np.ndarray]:
        """The arrays of step `name` (raises OutputError if absent or malformed)."""
        if name in self._arrays:
            return self._arrays[name]
        raw = read_untrusted(self.dir / f"{name}.npz", self.budget, self.owner)
        self.budget -= len(raw)
        try:
            with zipfile.ZipFile(io.BytesIO(raw)) as z:
                if sum(i.file_size for i in z.infolist()) > MAX_OUTPUT_BYTES:
                    raise OutputError("too large when unpacked")
            with np.load(io.BytesIO(raw), allow_pickle=False) as f:
                arrays = {k: f[k] for k in f.files}
        except OutputError:
            raise
        except Exception as e:  # noqa: BLE001 - a corrupt file is the submission's problem
            raise OutputError(
                f"{name}.npz is not a valid array file ({type(e).__name__})"
            ) from None
        for k, v in arrays.items():
            if v.dtype.kind not in "biuf":
                raise OutputError(f"{name}.npz:{k} has dtype {v.dtype}")
        self._arrays[name] = arrays
        return arrays


def cloud_arrays(arrays: dict, key: str, n: int | None = None, need_rgb: bool = False):
    """(xyz float64 (3, N), rgb uint8 (3, N) or None) of cloud `key` in a probe's arrays,
    validated; raises OutputError with a message for the student."""
    xyz = arrays.get(f"{key}_xyz")
    if xyz is None:
        raise OutputError("no point cloud was produced")
    if xyz.ndim != 2 or xyz.shape[0] != 3:
        raise OutputError(f"the cloud's xyzs have shape {xyz.shape}, not (3, N)")
    if n is not None and xyz.shape[1] != n:
        raise OutputError(f"the cloud has {xyz.shape[1]} points; it should have one per pixel, {n}")
    rgb = arrays.get(f"{key}_rgb")
    if rgb is not None and (rgb.shape != xyz.shape or rgb.dtype != np.uint8):
        raise OutputError(
            f"the cloud's rgbs have shape {rgb.shape} ({rgb.dtype}), not {xyz.shape} uint8"
        )
    if need_rgb and rgb is None:
        raise OutputError(
            "the cloud has no colours (declare its fields with BaseField.kRGBs "
            "and fill mutable_rgbs())"
        )
    return xyz.astype(np.float64), rgb


def cloud_to_arrays(key: str, cloud) -> dict[str, np.ndarray]:
    """A Drake PointCloud as probe arrays (kernel side)."""
    out = {f"{key}_xyz": np.array(cloud.xyzs(), dtype=np.float32, copy=True)}
    if cloud.has_rgbs():
        out[f"{key}_rgb"] = np.array(cloud.rgbs(), dtype=np.uint8, copy=True)
    return out


# Drake's image classes print as templates; students write their Python aliases.
PYTHON_NAMES = {
    f"Image[PixelType.k{t}]": f"Image{t}"
    for t in ("Depth32F", "Depth16U", "Rgba8U", "Rgb8U", "Bgra8U", "Bgr8U", "Grey8U", "Label16I")
}


def port_table(system) -> list[dict]:
    """A System's ports as data (kernel side): direction, name, kind, size or value type."""
    from pydrake.systems.framework import PortDataType

    rows = []
    for direction, count, get in (
        ("input", system.num_input_ports(), system.get_input_port),
        ("output", system.num_output_ports(), system.get_output_port),
    ):
        for i in range(count):
            port = get(i)
            row = {"direction": direction, "name": port.get_name()}
            if port.get_data_type() == PortDataType.kVectorValued:
                row.update(kind="vector", size=int(port.size()), type="")
            else:
                row.update(kind="abstract", size=0)
                try:
                    from pydrake.common import pretty_class_name

                    name = pretty_class_name(type(port.Allocate().get_value()))
                    row["type"] = PYTHON_NAMES.get(name, name)
                except Exception:  # noqa: BLE001 - e.g. an output whose allocator fails
                    row["type"] = "?"
            rows.append(row)
    return rows


def student_port(system, direction: str, name: str):
    """The student's System's `direction` ("input" or "output") port `name` (kernel side), or
    a ValueError that lists the ports it has instead."""
    inputs = direction == "input"
    if not (system.HasInputPort if inputs else system.HasOutputPort)(name):
        count = system.num_input_ports() if inputs else system.num_output_ports()
        get = system.get_input_port if inputs else system.get_output_port
        names = [get(i).get_name() for i in range(count)]
        raise ValueError(
            f"your System has no {direction} port named '{name}' (its {direction} ports: {names})"
        )
    return system.GetInputPort(name) if inputs else system.GetOutputPort(name)


def compare_ports(student: list, reference: list) -> tuple[float, list[str]]:
    """(fraction of the reference's port properties the student's ports match, what differs).
    Ports are matched by name; each reference port counts its existence, direction, kind and
    size or value type."""
    problems, total, good = [], 0, 0
    mine = {}
    for row in student if isinstance(student, list) else []:
        if isinstance(row, dict) and isinstance(row.get("name"), str):
            mine.setdefault(row["name"], row)
    for ref in reference:
        total += 4
        row = mine.get(ref["name"])
        if row is None:
            problems.append(f"no {ref['direction']} port named '{ref['name']}'")
            continue
        good += 1
        for key, label in (("direction", "an {} port"), ("kind", "a {} port")):
            if row.get(key) == ref[key]:
                good += 1
            else:
                problems.append(
                    f"'{ref['name']}' should be {label.format(ref[key])}, not {row.get(key)}"
                )
        if ref["kind"] == "vector":
            ok = row.get("size") == ref["size"]
            want = f"of size {ref['size']}"
            got = f"size {row.get('size')}"
        else:
            ok = row.get("type") == ref["type"]
            want = f"of type {ref['type']} (declare it with Value({ref['type']}(...)))"
            got = str(row.get("type"))
        if ok:
            good += 1
        else:
            problems.append(f"'{ref['name']}' should be {want}, not {got}")
    extra = [n for n in mine if n not in {r["name"] for r in reference}]
    if extra:
        problems.append(
            "extra ports "
            + ", ".join(f"'{n}'" for n in extra)
            + " (the reference has none of these; the diagram ignores them)"
        )
    return (good / total if total else 1.0), problems
