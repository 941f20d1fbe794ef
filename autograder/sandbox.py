"""Running student code: a child process with limits, as an unprivileged user, in private
namespaces.

Three isolation levels; `detect()` picks the strongest available, and every grade records which
one it ran at (and warns when it is not `full`):

- `full` (root, and the kernel lets us create namespaces - a root shell, CI, a VM):
  a new mount, PID, network and IPC namespace. In it, tmpfs mounts hide the solutions, the
  reference outputs, the git history and any extra paths (the batch's other submissions, the
  results); private size-limited tmpfs replace /tmp, /var/tmp, /dev/shm and /run/lock; only the
  loopback network exists. The sandbox's PID 1 is a tiny init that dies with its parent (the
  grader kills it on a timeout) and takes every process of the namespace with it: nothing the
  student starts survives the grade. The runner then drops to a uid of its own (a fresh one per
  concurrent sandbox, so process limits and signals never cross submissions), with no groups and
  no_new_privs, and resource limits.
- `uid` (root without namespace rights, e.g. an unprivileged Docker container such as
  Gradescope's): the same own-uid, no-groups, no_new_privs process with the same limits; files
  are protected by permissions only, so the grader refuses to grade while the solutions, the
  references, the git history or the batch's other files are readable by others
  (`exposed_secrets`; the Gradescope setup makes the references readable by root alone, and the
  zip has no solutions), the network is not cut, what the student writes in the shared /tmp
  counts towards the disk limit and is removed after, and processes are reaped by killing
  everything of that uid. Files elsewhere on the machine that everyone may read, it may read.
- `basic` (not root): a child process in its own session with the resource limits. Student code
  runs as you and can read what you can read, including the solutions and the references; use it
  to try the grader, not to grade.

Limits (see `Limits`): wall-clock time (the whole sandbox; cells and probe steps have their own
limits inside), CPU seconds, address space (RLIMIT_AS), processes (RLIMIT_NPROC, per uid),
file size, open files, and the scratch folder's size (polled by the grader).
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import json
import os
import resource
import shutil
import signal
import socket
import stat
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

LEVELS = ("full", "uid", "basic")
UID_BASE, UID_SLOTS = 64000, 64
TMP_DIRS = ("/tmp", "/var/tmp", "/dev/shm", "/run/lock")
TMP_POLL = 1.0  # s between the uid level's looks at what the student put in TMP_DIRS
# Covered by an empty tmpfs in the full level too: root's home (credentials, caches). What the
# grader needs from under it (a pyenv Python, say) is bound back read-only ("keep" paths).
PRIVATE_DIRS = ("/root",)

CLONE_NEWNS, CLONE_NEWIPC, CLONE_NEWNET, CLONE_NEWPID = 0x20000, 0x8000000, 0x40000000, 0x20000000
MS_RDONLY, MS_NOSUID, MS_NODEV, MS_NOEXEC = 1, 2, 4, 8
MS_REMOUNT, MS_BIND, MS_REC, MS_PRIVATE = 32, 4096, 16384, 1 << 18
PR_SET_PDEATHSIG, PR_SET_NO_NEW_PRIVS = 1, 38


class SandboxError(RuntimeError):
    pass


@dataclass
class Limits:
    """Resource limits of one sandbox. RLIMIT_AS is address space, not memory in use: Drake,
    VTK and the kernel's threads reserve far more than they touch. Measured on the perception
    solutions (their kernel, after the probe): 2.9 GB of address space, 0.77 GB resident, 23
    threads; with torch imported (integration/pose_estimator_swap, whose probe looks up the
    DOPE estimator), 3.5 GB of address space, 0.96 GB resident, 25 threads. The defaults leave
    about twice the torch-free figure, and 128 processes for the kernel, the runner and what a
    notebook starts (Graphviz's dot)."""

    wall: float = 600.0  # s, the whole sandbox
    cpu: int = 600  # s of CPU, per process
    memory: int = 6 << 30  # bytes of address space, per process
    processes: int = 128  # processes and threads of the sandbox's uid
    file_size: int = 64 << 20  # bytes, any one file
    open_files: int = 1024
    disk: int = 256 << 20  # bytes, the scratch folder
    tmpfs: int = 256 << 20  # bytes, each private /tmp, /dev/shm, ...


@dataclass
class RunInfo:
    level: str
    returncode: int | None = None
    seconds: float = 0.0
    killed: str = ""  # why the grader killed it: "time", "disk", ""
    warnings: list[str] = field(default_factory=list)
    stderr: str = ""


# --- What the machine allows --------------------------------------------------------------------

_detected: dict = {}


def _libc():
    return ctypes.CDLL(None, use_errno=True)


def _namespaces_work() -> bool:
    """Whether this (root) process may create mount, PID and network namespaces (tried in a
    throwaway child)."""
    pid = os.fork()
    if pid == 0:
        try:
            ok = _libc().unshare(CLONE_NEWNS | CLONE_NEWPID | CLONE_NEWNET | CLONE_NEWIPC) == 0
        except Exception:  # noqa: BLE001
            ok = False
        os._exit(0 if ok else 1)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status) == 0


def _uid_can_run_python() -> bool:
    if "python_as_uid" not in _detected:
        try:
            done = subprocess.run(
                [sys.executable, "-S", "-c", "pass"],
                user=UID_BASE + UID_SLOTS,
                group=UID_BASE + UID_SLOTS,
                extra_groups=[],
                timeout=30,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                cwd="/",
            )
            _detected["python_as_uid"] = done.returncode == 0
        except (OSError, subprocess.SubprocessError):
            _detected["python_as_uid"] = False
    return _detected["python_as_uid"]


def detect(requested: str = "auto") -> tuple[str, list[str]]:
    """(level, warnings) for `requested` ('auto' or one of LEVELS; 'auto' honours the
    environment variable AUTOGRADER_ISOLATION, to try a weaker level on purpose)."""
    if requested == "auto" and os.environ.get("AUTOGRADER_ISOLATION"):
        requested = os.environ["AUTOGRADER_ISOLATION"]
    if requested not in ("auto",) + LEVELS:
        raise SandboxError(f"isolation must be auto, full, uid or basic, not {requested!r}")
    if "full" not in _detected:
        _detected["root"] = os.geteuid() == 0
        _detected["full"] = _detected["root"] and _namespaces_work()
    available = "full" if _detected["full"] else "uid" if _detected["root"] else "basic"
    warnings = []
    level = available if requested == "auto" else requested
    if LEVELS.index(level) < LEVELS.index(available):
        warnings.append(
            f"isolation '{requested}' is not available here (not root, or no "
            f"namespaces); using '{available}'"
        )
        level = available
    if level == "uid" and not _uid_can_run_python():
        warnings.append(
            f"isolation 'uid' is not possible: an unprivileged user cannot run "
            f"this Python ({sys.executable}; it lives under a folder only root can "
            "enter). Install Python where every user can read it; using 'basic'"
        )
        level = "basic"
    if level == "uid":
        warnings.append(
            "isolation 'uid': student code ran as an unprivileged user of its own "
            "with limits, but without private namespaces: it could use the network "
            "and read world-readable files (keep the references readable by root "
            "only)"
        )
    elif level == "basic" and _detected["root"]:
        warnings.append(
            "isolation 'basic' as root: student code ran as root, and root is not "
            "bound by the process limit; use it only to debug the grader"
        )
    elif level == "basic":
        warnings.append(
            "isolation 'basic': student code ran as the grader's own user, with "
            "limits but no other isolation; it could read the solutions and the "
            "references. Grade as root (or in the Docker image, or on Gradescope) "
            "for real grades"
        )
    return level, warnings


# --- Uids and scratch folders -------------------------------------------------------------------


def leftover_processes() -> dict:
    """{uid: pids} of the sandbox uids that no running grader holds (their lock is free) but
    that still have processes: what a finished sandbox left behind. The uids of sandboxes that
    are running right now (another grader, another test worker) are not looked at."""
    lock_dir = Path(tempfile.gettempdir()) / "autograder-uids"
    found = {}
    for uid in range(UID_BASE, UID_BASE + UID_SLOTS):
        lock = lock_dir / f"{uid}.lock"
        if not lock.exists():
            pids = processes_of(uid)
        else:
            fd = os.open(lock, os.O_RDWR)
            try:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    continue  # in use by a running sandbox
                pids = processes_of(uid)
            finally:
                os.close(fd)
        if pids:
            found[uid] = pids
    return found


@contextlib.contextmanager
def sandbox_uid():
    """A uid no other running sandbox has (flock on a lock file per uid), without a passwd
    entry; yields (uid, gid)."""
    lock_dir = Path(tempfile.gettempdir()) / "autograder-uids"
    lock_dir.mkdir(mode=0o700, exist_ok=True)
    import pwd

    for uid in range(UID_BASE, UID_BASE + UID_SLOTS):
        try:
            pwd.getpwuid(uid)
            continue  # a real user: not ours
        except KeyError:
            pass
        fd = os.open(lock_dir / f"{uid}.lock", os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        try:
            kill_uid(uid)  # anything a crashed grader left behind
            yield uid, uid
        finally:
            os.close(fd)
        return
    raise SandboxError(f"all {UID_SLOTS} sandbox uids are in use")


@dataclass
class Scratch:
    """A scratch folder: `root` (the grader's, mode 0711) holding `work` (the notebook's folder
    and the sandbox's HOME) and `out` (the runner's and the probe's outputs), both owned by the
    sandbox's uid, mode 0700."""

    root: Path
    work: Path
    out: Path

    @classmethod
    def create(cls, uid: int | None) -> "Scratch":
        root = Path(tempfile.mkdtemp(prefix="autograder-"))
        os.chmod(root, 0o711)
        work, out = root / "work", root / "out"
        for d in (work, out):
            d.mkdir(mode=0o700)
            if uid is not None:
                os.chown(d, uid, uid)
        return cls(root, work, out)

    def size(self, cap_entries: int = 20000) -> int:
        """Bytes under the scratch folder (a huge number of entries counts as too much)."""
        total, entries = 0, 0
        for dirpath, dirnames, filenames in os.walk(self.root):
            for name in filenames:
                entries += 1
                try:
                    total += os.lstat(os.path.join(dirpath, name)).st_blocks * 512
                except OSError:
                    pass
            entries += len(dirnames)
            if entries > cap_entries:
                return 1 << 62
        return total

    def remove(self) -> None:
        shutil.rmtree(self.root, ignore_errors=True)


def processes_of(uid: int) -> list[int]:
    """The live processes (not zombies, which only their parent can reap) of `uid`."""
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/status") as f:
                    zombie = False
                    for line in f:
                        if line.startswith("State:"):
                            zombie = line.split()[1] in ("Z", "X")
                        elif line.startswith("Uid:"):
                            if int(line.split()[1]) == uid and not zombie:
                                pids.append(int(entry))
                            break
            except (OSError, ValueError, IndexError):
                pass
    return pids


def kill_uid(uid: int, rounds: int = 50) -> bool:
    """Kills every process of `uid` (as that uid, kill(-1): a fork bomb cannot outrun it);
    returns whether none is left. (A forked child does it: exec'ing a helper could fail where
    that uid cannot reach the interpreter.)"""
    for _ in range(rounds):
        if not processes_of(uid):
            return True
        pid = os.fork()
        if pid == 0:  # only system calls here, then _exit
            try:
                os.setgroups([])
                os.setgid(uid)
                os.setuid(uid)
                os.kill(-1, signal.SIGKILL)
            except BaseException:  # noqa: BLE001
                pass
            os._exit(0)
        os.waitpid(pid, 0)
        time.sleep(0.02)
    return not processes_of(uid)


# --- Launching ----------------------------------------------------------------------------------


def readable_by_others(path) -> Path | None:
    """A file or folder at or under `path` that a user with no claim on it (neither its owner
    nor in its group: the sandbox's fresh uid) could read, or None. A folder on the way that
    such a user cannot enter protects everything under it."""
    path = Path(path)
    if not path.exists():
        return None
    for parent in reversed(path.resolve().parents):
        if not os.stat(parent).st_mode & stat.S_IXOTH:
            return None
    if path.is_file():
        return path if os.stat(path).st_mode & stat.S_IROTH else None
    for folder, dirs, files in os.walk(path):
        mode = os.stat(folder).st_mode
        if not mode & stat.S_IXOTH:
            dirs[:] = []
            continue
        if mode & stat.S_IROTH and (dirs or files):
            return Path(folder)  # its names can be listed
        for name in files:
            if os.lstat(os.path.join(folder, name)).st_mode & stat.S_IROTH:
                return Path(folder) / name
    return None


def exposed_secrets(hidden) -> list[tuple[Path, Path]]:
    """[(hidden path, what under it the sandbox's user could read)]: at the `uid` level files
    are protected by their permissions alone."""
    out = []
    for p in hidden:
        found = readable_by_others(p)
        if found is not None:
            out.append((Path(p), found))
    return out


def _owned_size(uid: int) -> int:
    """Bytes in what the sandbox's `uid` made directly in the shared temporary folders (at the
    `uid` level they are the machine's own, not private tmpfs)."""
    total = 0
    for top in TMP_DIRS:
        try:
            entries = list(os.scandir(top))
        except OSError:
            continue
        for entry in entries:
            try:
                st = entry.stat(follow_symlinks=False)
            except OSError:
                continue
            if st.st_uid != uid:
                continue
            if stat.S_ISDIR(st.st_mode):
                for folder, _, files in os.walk(entry.path):
                    for name in files:
                        with contextlib.suppress(OSError):
                            total += os.lstat(os.path.join(folder, name)).st_size
            else:
                total += st.st_size
    return total


def _remove_owned(uid: int) -> None:
    """Removes what the sandbox's `uid` left directly in the shared temporary folders."""
    for top in TMP_DIRS:
        with contextlib.suppress(OSError):
            for entry in os.scandir(top):
                with contextlib.suppress(OSError):
                    if entry.stat(follow_symlinks=False).st_uid != uid:
                        continue
                    if entry.is_dir(follow_symlinks=False):
                        shutil.rmtree(entry.path, ignore_errors=True)
                    else:
                        os.unlink(entry.path)


def run(
    argv: list[str],
    env: dict,
    limits: Limits,
    level: str,
    scratch: Scratch,
    uid: int | None = None,
    hide: list[Path] = (),
    keep: list[Path] = (),
) -> RunInfo:
    """Runs `argv` in the sandbox and waits for it (at most `limits.wall`). `hide`: paths the
    student must not see (full level); `keep`: paths under the private /tmp it still needs
    (the grader's own code or interpreter, when they live there)."""
    info = RunInfo(level=level)
    config = {
        "level": level,
        "argv": argv,
        "env": env,
        "limits": asdict(limits),
        "uid": uid,
        "gid": uid,
        "cwd": str(scratch.work),
        "scratch": str(scratch.root),
        "hide": [str(p) for p in hide],
        "keep": [str(p) for p in keep],
    }
    stderr_path = scratch.root / "sandbox.stderr"
    t = time.monotonic()
    # At the uid level /tmp and the like are shared: what the student writes there counts
    # towards the disk limit too (looked at every TMP_POLL s: it means walking them).
    shared_tmp = level == "uid" and uid is not None
    next_tmp_poll = t
    with open(stderr_path, "wb") as stderr:
        proc = subprocess.Popen(
            [sys.executable, "-m", "autograder.sandbox", json.dumps(config)],
            cwd=str(Path(__file__).resolve().parents[1]),
            stdin=subprocess.DEVNULL,
            stdout=stderr,
            stderr=stderr,
            start_new_session=True,
            close_fds=True,
            env={
                "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
                "PYTHONPATH": str(Path(__file__).resolve().parents[1]),
            },
        )
        try:
            while True:
                try:
                    info.returncode = proc.wait(timeout=0.25)
                    break
                except subprocess.TimeoutExpired:
                    pass
                now = time.monotonic()
                if now - t > limits.wall:
                    info.killed = "time"
                elif scratch.size() > limits.disk:
                    info.killed = "disk"
                elif shared_tmp and now >= next_tmp_poll:
                    next_tmp_poll = now + TMP_POLL
                    if scratch.size() + _owned_size(uid) > limits.disk:
                        info.killed = "disk"
                if info.killed:
                    _kill(proc, level, uid)
                    info.returncode = proc.wait()
                    break
        finally:
            if proc.poll() is None:
                _kill(proc, level, uid)
                proc.wait()
            if uid is not None and level in ("full", "uid"):
                if not kill_uid(uid):
                    info.warnings.append("some of the submission's processes could not be killed")
                if level == "uid":
                    _remove_owned(uid)
            elif level == "basic":
                with contextlib.suppress(OSError):
                    os.killpg(proc.pid, signal.SIGKILL)
    info.seconds = time.monotonic() - t
    try:
        data = stderr_path.read_bytes()
        info.stderr = data[-4000:].decode("utf-8", "replace")
    except OSError:
        pass
    if info.returncode == 97:
        raise SandboxError("could not create the sandbox's namespaces: " + info.stderr[-500:])
    return info


def _kill(proc, level, uid):
    with contextlib.suppress(OSError):
        os.killpg(proc.pid, signal.SIGKILL)
    with contextlib.suppress(OSError):
        proc.kill()
    if uid is not None and level in ("full", "uid"):
        kill_uid(uid)


# --- Inside: the wrapper that sets the sandbox up, then execs the runner ------------------------


def _mount(source, target, fstype, flags, data=None):
    libc = _libc()
    enc = lambda s: None if s is None else str(s).encode()  # noqa: E731
    if libc.mount(enc(source), enc(target), enc(fstype), ctypes.c_ulong(flags), enc(data)) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"mount {target}: {os.strerror(err)}")


def _loopback_up():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        ifreq = struct.pack("16sh22x", b"lo", 0)
        flags = struct.unpack("16sh22x", fcntl.ioctl(s, 0x8913, ifreq))[1]  # SIOCGIFFLAGS
        fcntl.ioctl(s, 0x8914, struct.pack("16sh22x", b"lo", flags | 0x1))  # SIOCSIFFLAGS, IFF_UP
    finally:
        s.close()


def _set_limits(limits: dict, level: str) -> None:
    def lower(which, value):
        soft, hard = resource.getrlimit(which)
        value = value if hard == resource.RLIM_INFINITY else min(value, hard)
        resource.setrlimit(which, (value, value))

    lower(resource.RLIMIT_AS, limits["memory"])
    lower(resource.RLIMIT_CPU, limits["cpu"])
    lower(resource.RLIMIT_FSIZE, limits["file_size"])
    lower(resource.RLIMIT_NOFILE, limits["open_files"])
    lower(resource.RLIMIT_CORE, 0)
    processes = limits["processes"]
    if level == "basic":  # RLIMIT_NPROC counts all of this user's processes, not just ours
        processes += len(processes_of(os.getuid()))
    lower(resource.RLIMIT_NPROC, processes)


def _drop_privileges(config) -> None:
    os.setgroups([])
    os.setgid(config["gid"])
    os.setuid(config["uid"])
    _libc().prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0)


def _exec(config) -> None:
    os.chdir(config["cwd"])
    os.execve(config["argv"][0], config["argv"], config["env"])


def _under(path: str, parents) -> bool:
    return any(path == p or path.startswith(p.rstrip("/") + "/") for p in parents)


def _full(config) -> None:
    """Root: namespaces, mounts, then a PID 1 that runs the runner as the sandbox's uid."""
    libc = _libc()
    covered = [d for d in TMP_DIRS + PRIVATE_DIRS if os.path.isdir(d) and not os.path.islink(d)]
    # Paths that live under a covered folder and must stay visible: opened now, bound back after.
    rebind = [p for p in [config["scratch"]] + config["keep"] if _under(p, covered)]
    if libc.unshare(CLONE_NEWNS | CLONE_NEWPID | CLONE_NEWNET | CLONE_NEWIPC) != 0:
        print(f"unshare: {os.strerror(ctypes.get_errno())}", file=sys.stderr)
        os._exit(97)
    _mount(None, "/", None, MS_REC | MS_PRIVATE)
    # Opened in the new mount namespace (a bind mount's source must be in ours).
    fds = {p: os.open(p, os.O_PATH | os.O_DIRECTORY) for p in rebind if os.path.isdir(p)}
    pid = os.fork()
    if pid:

        def forward(signum, frame):
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)

        signal.signal(signal.SIGTERM, forward)
        signal.signal(signal.SIGINT, forward)
        _, status = os.waitpid(pid, 0)
        os._exit(max(0, os.waitstatus_to_exitcode(status)))
    # PID 1 of the new namespace.
    # (getppid() is 0 here, the parent being outside the namespace; if it died before this
    # line, the grader's own timeout and its kill of the uid's processes still end us.)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    try:
        _mount("proc", "/proc", "proc", MS_NOSUID | MS_NODEV | MS_NOEXEC)
        for d in covered:
            mode, size = ("1777", config["limits"]["tmpfs"]) if d in TMP_DIRS else ("755", 1 << 20)
            _mount("tmpfs", d, "tmpfs", MS_NOSUID | MS_NODEV, f"size={size},mode={mode}")
        for p, fd in fds.items():
            os.makedirs(p, mode=0o755, exist_ok=True)
            _mount(f"/proc/self/fd/{fd}", p, None, MS_BIND | MS_REC)
            if p != config["scratch"]:
                _mount(None, p, None, MS_BIND | MS_REMOUNT | MS_RDONLY)
            os.close(fd)
        for p in config["hide"]:
            if os.path.isdir(p):
                _mount(
                    "tmpfs",
                    p,
                    "tmpfs",
                    MS_NOSUID | MS_NODEV | MS_NOEXEC | MS_RDONLY,
                    "size=4k,mode=000",
                )
            elif os.path.isfile(p):
                _mount("/dev/null", p, None, MS_BIND)
        _loopback_up()
    except OSError as e:
        print(f"sandbox set-up failed: {e}", file=sys.stderr)
        os._exit(97)
    child = os.fork()
    if child == 0:
        try:
            _drop_privileges(config)
            _set_limits(config["limits"], "full")
            _exec(config)
        except BaseException as e:  # noqa: BLE001
            print(f"sandbox: cannot start {config['argv'][:3]}: {e!r}", file=sys.stderr)
        os._exit(127)
    # The init: reap everything; leave (killing the namespace) when the runner is done.
    while True:
        try:
            pid, status = os.wait()
        except ChildProcessError:
            os._exit(1)
        if pid == child:
            os._exit(max(0, os.waitstatus_to_exitcode(status)))


def main(config: dict) -> None:
    level = config["level"]
    if level == "full":
        _full(config)
    if level == "uid":
        _drop_privileges(config)
    _set_limits(config["limits"], level)
    _exec(config)


if __name__ == "__main__":
    main(json.loads(sys.argv[1]))
