"""The course's autograder: grades exercise notebooks against reference outputs.

An exercise notebook asks a student to write one System (or the one function a System is built
around) and drop it into a working diagram. `python -m autograder grade NOTEBOOK` runs the
notebook headless, takes the student's System out of it, checks its ports against the reference
System's, wires it into the reference diagram in place of the reference, runs seeded scenarios,
and compares the student's outputs and the diagram's outputs with stored reference outputs,
within stated tolerances. Each check has a name, a weight, a score with partial credit, and
feedback that names the mistake when the grader recognises it.

Commands (`python -m autograder --help`):

    grade NOTEBOOK [--exercise NAME] [--json FILE]   one notebook
    batch DIR --out grades.csv --workers N           a class, in parallel, resumable
    similarity DIR [--json FILE]                     the submissions that share code
    gradebook grades.csv --out FILE [--roster CSV]   a batch's grades for the LMS (Canvas)
    gradescope --out autograder.zip                  the zip Gradescope runs
    references [--check] [--inputs]                  regenerate / verify the stored references
    exercises [--check]                              write / verify exercises/ from solutions/
    list                                             the exercises and their checks

Architecture (who runs what, and why the score is out of the student's reach):

- The grader (this process, `grade.py`) never imports student code. It reads the submission
  as JSON data, copies its cells' sources into a fresh scratch folder, and starts the sandbox.
- The sandbox (`sandbox.py`) runs `runner.py` as an unprivileged uid of its own, with limits
  on wall-clock time, CPU time, address space, processes, file size and disk; as root, also in
  private mount, PID, network and IPC namespaces where the solutions, the reference outputs,
  the git history, the batch's other submissions and the results are hidden, /tmp is private,
  and everything dies with the sandbox. Without root it degrades (see sandbox.py), and every
  grade records and warns which isolation it had.
- The runner executes the notebook with nbclient in a fresh kernel (cell and notebook time
  limits; errors recorded, the next cell still runs), then one more cell in the same kernel:
  the probe (`probe.py`). The probe takes the student's System out of the namespace, refuses it
  if it is missing, unimplemented or not the student's own (a wrapper of Drake's class), builds
  it, lists its ports, runs the exercise's seeded scenarios (each with a time limit) and writes
  raw numbers (.npz, no pickles) and a small JSON. The kernel is then killed outright.
- The grader reads those files without trusting them (no symlinks, bounded sizes, numeric
  dtypes, validated shapes) and compares them with the references (`autograder/references/`),
  which only it can read. So a submission can at most produce outputs: printing, raising,
  exiting, writing files or patching the grader inside its kernel changes no score, and one
  submission's failure costs only that submission.

Layout:

    exercise.py      the Exercise interface, the probe's report, reading its outputs
    exercises/       one module per exercise (`EXERCISE = ...`): its scenarios, probe, checks
    probe.py         the kernel side: taking the student's object, ownership checks
    runner.py        the sandboxed notebook runner
    sandbox.py       isolation levels and limits
    grade.py         grading one notebook;  batch.py  a class;  gradescope.py  the zip
    similarity.py    code shared between submissions, or with the library
    gradebook.py     the feedback page of a grade, and the LMS gradebook of a batch
    policy.py        Gradescope's submission metadata, the late policy, checks' visibility
    results.py       checks, grades, Gradescope's results.json
    checks.py        numeric helpers shared by the checks
    scenes.py        the seeded station camera images (rendered by `references --inputs`)
    references.py    `references`;  generate.py  `exercises`;  selfcheck.py  `self_check`
    inputs/          the seeded inputs (public: the sandbox may read them)
    references/      the reference outputs (secret: hidden from the sandbox)

The exercises (`python -m autograder list`, by chapter): systems/pid_controller,
systems/velocity_estimator; station/scenario, station/diff_ik; perception/depth_to_point_cloud,
perception/point_cloud_concatenation, perception/pnp, perception/segmentation, perception/icp;
planning/plan_runner, planning/stowing_domain, planning/pa_bt_step, planning/open_door,
planning/place_behaviour; integration/pose_estimator_swap, integration/robust_tree,
integration/clutter_grasp. Each chapter's "Exercises" section lists its own.

Adding an exercise: write its solution notebook's source `solutions/<area>/<name>.py` (jupytext
percent format; the student's part between `# BEGIN SOLUTION` and `# END SOLUTION`, a self-check
cell), add `autograder/exercises/<name>.py` with a subclass of `Exercise` (its checks,
`make_input_sets`, `reference`, `probe`, `reduce`, `grade`; see the exercises there), then run
`python -m autograder references --inputs --exercise <area>/<name>` and `python -m course
refresh` (which writes the notebook, its checked outputs and exercises/). The tests pick it up:
its solution must score full marks and its unmodified exercise zero. Add its test module,
`tests/test_exercises_<area>_<name>.py` (one batch of typical wrong submissions, as the others),
to `LONGEST_FIRST` in tests/conftest.py, and its notebook to its chapter's "Exercises" section
(the area is the chapter: `autograder.exercises.AREAS`).

In a notebook, `self_check(exercise, System)` (selfcheck.py) runs the same probe and checks
against the reference implementation computed on the spot, and prints the grade.
"""

from autograder.selfcheck import self_check

__all__ = ["self_check"]
