"""`python -m autograder similarity DIR`: which submissions share code, with each other or with
the course's own implementation of the exercise's System.

What is compared is the code a student wrote: the code cells of the submission that are not
cells of the exercise notebook as handed out (the cells whose stub the student filled in, and
any the student added), without the lines the handout already has (its code is boilerplate).
The comparison is copydetect's (MOSS-style winnowing over pygments tokens, with every name
replaced by its kind, so renaming variables, reformatting or rewording comments changes
nothing): the share of each side's filtered code that the other holds. A pair is reported
when either share reaches the threshold, with the lines that match.

The library's side is the source of the module(s) that define the exercise's reference
implementation (`Exercise.reference()`; a reference written in C++ has no source and is left
out). A student who pastes it, whole or in part, shares most of their code with it.
"""

from __future__ import annotations

import dataclasses
import inspect
import io
import json
import sys
from pathlib import Path

from autograder import paths
from autograder.exercises import get

# copydetect's fingerprints: k-grams of NOISE characters of the filtered code (shorter matches
# are ignored as coincidence), winnowed so that every match of GUARANTEE characters is found.
NOISE = 25
GUARANTEE = 35
THRESHOLD = 0.6  # the share of a side's code the other holds that is reported
LIBRARY = "library"  # the name of the library's side in a report
MAX_LINES_SHOWN = 12  # matching lines printed per pair


class SimilarityError(ValueError):
    pass


@dataclasses.dataclass
class Source:
    """One side of a comparison: a submission's student-written code, or the library's."""

    name: str
    code: str


@dataclasses.dataclass
class Match:
    """Two sources and how much they share: `share_a` of a's filtered code is in b's, and
    `share_b` of b's in a's; `lines_a`/`lines_b` are the matching lines (1-based, inclusive
    ranges of each source's code)."""

    a: str
    b: str
    share_a: float
    share_b: float
    lines_a: list[tuple[int, int]]
    lines_b: list[tuple[int, int]]

    @property
    def share(self) -> float:
        return max(self.share_a, self.share_b)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self) | {"share": self.share}


def _code_cells(nb: dict) -> list[str]:
    out = []
    for cell in nb.get("cells", []):
        if cell.get("cell_type") != "code":
            continue
        source = cell.get("source", "")
        source = "".join(source) if isinstance(source, list) else str(source)
        # IPython's magics and shell escapes are not Python.
        lines = [line for line in source.splitlines() if not line.lstrip().startswith(("%", "!"))]
        out.append("\n".join(lines).strip("\n"))
    return out


def student_code(nb: dict, handout: dict | None) -> str:
    """The code cells of notebook `nb` (a dict) that are not code cells of `handout` (the
    exercise notebook as handed out; None: every code cell), each headed by a comment that
    says which cell it is."""
    given = set(_code_cells(handout)) if handout is not None else set()
    parts = []
    for k, source in enumerate(_code_cells(nb)):
        if source and source not in given:
            parts.append(f"# cell {k}\n{source}")
    return "\n\n".join(parts) + "\n"


def library_code(exercise) -> str:
    """The source of the modules that define `exercise`'s reference implementation ("" when
    it is compiled code)."""
    reference = exercise.reference()
    objects = list(reference.values()) if isinstance(reference, dict) else [reference]
    files = []
    for obj in objects:
        try:
            path = inspect.getsourcefile(obj)
        except TypeError:  # a C++ class or function
            continue
        if path and path not in files:
            files.append(path)
    return "\n\n".join(Path(p).read_text() for p in files)


def _fingerprint(source: Source, boilerplate):
    from copydetect import CodeFingerprint

    return CodeFingerprint(
        f"{source.name}.py",
        NOISE,
        GUARANTEE - NOISE + 1,
        boilerplate=boilerplate,
        fp=io.StringIO(source.code),
    )


def _lines(code: str, slices) -> list[tuple[int, int]]:
    """The character slices (2 x N) of `code` as merged 1-based line ranges."""
    out = []
    for start, end in zip(*slices):
        first = code.count("\n", 0, int(start)) + 1
        last = code.count("\n", 0, max(int(start), int(end) - 1)) + 1
        if out and first <= out[-1][1] + 1:
            out[-1] = (out[-1][0], max(out[-1][1], last))
        else:
            out.append((first, last))
    return out


def compare(sources: list[Source], boilerplate: str = "") -> list[Match]:
    """Every pair of `sources`, most similar first (`boilerplate`: code every side was given,
    which counts for none)."""
    from copydetect import compare_files

    given = None
    if boilerplate.strip():
        given = list(_fingerprint(Source("handout", boilerplate), None).hashes)
    prints = [_fingerprint(s, given) for s in sources]
    matches = []
    for i in range(len(sources)):
        for j in range(i + 1, len(sources)):
            if not prints[i].hashes or not prints[j].hashes:
                shares, slices = (0.0, 0.0), ([[], []], [[], []])
            else:
                _, shares, slices = compare_files(prints[i], prints[j])
            matches.append(
                Match(
                    sources[i].name,
                    sources[j].name,
                    float(shares[0]),
                    float(shares[1]),
                    _lines(prints[i].raw_code, slices[0]),
                    _lines(prints[j].raw_code, slices[1]),
                )
            )
    matches.sort(key=lambda m: (-m.share, m.a, m.b))
    return matches


@dataclasses.dataclass
class Report:
    """The similarity of one exercise's submissions: the sources compared, every pair
    (`matches`, most similar first), the threshold, and the submissions that could not be read
    (`unreadable`: name -> why)."""

    exercise: str
    sources: list[Source]
    matches: list[Match]
    threshold: float
    unreadable: dict

    def flagged(self) -> list[Match]:
        return [m for m in self.matches if m.share >= self.threshold]

    def most_similar(self, name: str) -> Match | None:
        """The pair of `name` that shares the most."""
        pairs = [m for m in self.matches if name in (m.a, m.b)]
        return pairs[0] if pairs else None

    def text(self) -> str:
        code = {s.name: s.code.splitlines() for s in self.sources}
        out = [
            f"{self.exercise}: {len(self.sources) - (LIBRARY in code)} submissions and the "
            f"library compared; {len(self.flagged())} pairs share at least "
            f"{100 * self.threshold:.0f} % of one side's code"
        ]
        for name, why in sorted(self.unreadable.items()):
            out.append(f"  not compared: {name}: {why}")
        for m in self.flagged():
            out.append(
                f"\n{m.a} ~ {m.b}: {100 * m.share_a:.0f} % of {m.a}'s code is in {m.b}'s, "
                f"{100 * m.share_b:.0f} % of {m.b}'s in {m.a}'s"
            )
            shown = 0
            for first, last in m.lines_a:
                for n in range(first, last + 1):
                    if shown == MAX_LINES_SHOWN:
                        break
                    out.append(f"  {m.a}:{n}: {code[m.a][n - 1]}")
                    shown += 1
            total = sum(last - first + 1 for first, last in m.lines_a)
            if total > shown:
                out.append(f"  ... ({total - shown} more matching lines)")
        return "\n".join(out)

    def to_dict(self) -> dict:
        return {
            "exercise": self.exercise,
            "threshold": self.threshold,
            "flagged": [m.to_dict() for m in self.flagged()],
            "pairs": [m.to_dict() for m in self.matches],
            "unreadable": self.unreadable,
            "code": {s.name: s.code for s in self.sources},
        }


def handout(exercise) -> dict | None:
    """The exercise notebook as handed out (exercises/), or None where it is not shipped."""
    path = paths.EXERCISES / exercise.notebook
    return json.loads(path.read_text()) if path.exists() else None


def similarity(notebooks: dict[str, Path], exercise, threshold: float = THRESHOLD) -> Report:
    """The Report on `notebooks` (name -> path), all submissions of `exercise` (an Exercise)."""
    from autograder.grade import SubmissionError, read_notebook

    if not 0 < threshold <= 1:
        raise SimilarityError(f"the threshold is a share of the code, in (0, 1]; got {threshold}")
    given = handout(exercise)
    sources, unreadable = [], {}
    for name, path in sorted(notebooks.items()):
        try:
            nb = read_notebook(Path(path))
        except SubmissionError as e:
            unreadable[name] = str(e)
            continue
        sources.append(Source(name, student_code(nb, given)))
    library = library_code(exercise)
    if library:
        sources.append(Source(LIBRARY, library))
    boilerplate = "\n\n".join(_code_cells(given)) if given is not None else ""
    return Report(exercise.name, sources, compare(sources, boilerplate), threshold, unreadable)


def reports(
    directory, exercise: str | None = None, threshold: float = THRESHOLD
) -> dict[str, Report]:
    """A Report per exercise of the notebooks under `directory` (each notebook's exercise as
    `batch` finds it; a submission's name is its path relative to `directory`)."""
    from autograder.batch import find_submissions
    from autograder.grade import SubmissionError, read_notebook, which_exercise

    directory = Path(directory)
    if not directory.is_dir():
        raise SimilarityError(f"{directory} is not a folder of submissions")
    groups: dict[str, dict[str, Path]] = {}
    unknown = {}
    for path in find_submissions(directory):
        name = path.relative_to(directory).as_posix()
        try:
            nb = read_notebook(path)
            ex = which_exercise(path, nb, exercise)
        except SubmissionError as e:
            unknown[name] = str(e)
            continue
        groups.setdefault(ex.name, {})[name] = path
    if not groups and not unknown:
        raise SimilarityError(f"no notebooks (*.ipynb) under {directory}")
    out = {
        name: similarity(notebooks, get(name), threshold)
        for name, notebooks in sorted(groups.items())
    }
    if unknown:
        for report in out.values():
            report.unreadable.update(unknown)
        if not out:
            raise SimilarityError(
                "no submission could be matched to an exercise: "
                + "; ".join(f"{n}: {why}" for n, why in sorted(unknown.items()))
            )
    return out


def main(directory, exercise=None, threshold=None, json_path=None, out=sys.stdout) -> int:
    """The command: prints each exercise's report (and writes them as JSON)."""
    found = reports(directory, exercise, THRESHOLD if threshold is None else threshold)
    for report in found.values():
        print(report.text(), file=out)
    if json_path is not None:
        from autograder.results import write_json_atomic

        write_json_atomic(json_path, {name: r.to_dict() for name, r in found.items()})
    return 0


__all__ = [
    "GUARANTEE",
    "LIBRARY",
    "NOISE",
    "THRESHOLD",
    "Match",
    "Report",
    "SimilarityError",
    "Source",
    "compare",
    "handout",
    "library_code",
    "reports",
    "similarity",
    "student_code",
]
