"""Fuzzing the command line: random option values and corrupted input files.

Every case runs ``python -m keylfd.cli ...`` in a child process whose address
space is capped (``RLIMIT_AS``, :data:`MEMORY_LIMIT`) so that a runaway
allocation fails the case instead of taking the machine down, and asserts:

* exit status 0 or 2 (a user mistake is one line and status 2);
* no Python traceback on stderr;
* every input file is byte-for-byte what it was before the command ran.

The cases are drawn from one seeded generator (:data:`SEED`), a bounded number
of them per command (``KEYLFD_FUZZ_CASES`` scales it), so a failure is
reproducible by its test id.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from keylfd.skill import Skill
from keylfd.data.synthetic import synthetic_demoset, synthetic_observations
from keylfd.execution.trajectory import spline

SEED = 20261217
#: Address-space cap of every child: keylfd with MuJoCo and a renderer fits easily; a runaway
#: allocation does not.
MEMORY_LIMIT = 3 << 30
#: Cases per command (the whole file takes one to two minutes on one core at 1).
SCALE = max(1, int(os.environ.get("KEYLFD_FUZZ_CASES", "1")))

#: Option values: valid, out of range, not numbers, extreme.
NUMBERS = ("0", "1", "2", "-1", "0.5", "1e-9", "1e-3", "0.01", "1e9", "1e308", "4294967296", "nan", "inf",
           "-inf", "abc", "", "0x10", "3.7")


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def _digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


# -- corrupted files --------------------------------------------------------------------------------

def _truncated(data: bytes, rng: np.random.Generator) -> bytes:
    return data[: int(rng.integers(0, max(len(data), 1)))]


def _bit_flipped(data: bytes, rng: np.random.Generator) -> bytes:
    out = bytearray(data)
    for _ in range(int(rng.integers(1, 9))):
        i = int(rng.integers(0, len(out)))
        out[i] ^= 1 << int(rng.integers(0, 8))
    return bytes(out)


def _foreign(data: bytes, rng: np.random.Generator) -> bytes:
    choices = (b"", json.dumps({"format": "keylfd.skill", "version": 1}).encode(),
               b"\x89PNG\r\n\x1a\n" + rng.bytes(500), rng.bytes(2000), b"PK\x03\x04" + rng.bytes(300),
               b"SQLite format 3\x00" + rng.bytes(1000), "t,x,y,z\n\u00e9\u00e8".encode("latin-1"),
               b"\xff\xfe\xfd invalid utf-8 \x80\x81\n" * 20)
    return choices[int(rng.integers(0, len(choices)))]


CORRUPTIONS = {"truncated": _truncated, "bitflip": _bit_flipped, "foreign": _foreign}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """The valid input files every case starts from (never written by a case)."""
    d = tmp_path_factory.mktemp("fuzz_inputs")
    demos = synthetic_demoset()
    demos.save(d / "demos.npz")
    Skill.learn(demos, restarts=1, random_state=0).save(d / "skill.npz")
    np.savetxt(d / "obs.csv", synthetic_observations(True), delimiter=",")
    np.save(d / "obs.npy", synthetic_observations(False))
    np.savez(d / "obs.npz", observations=synthetic_observations(True))
    down = [0.0, 1.0, 0.0, 0.0]
    spline(np.array([[0.45, 0.0, 0.25, *down], [0.5, 0.05, 0.2, *down]]), v_avg=0.1).write_csv(d / "traj.csv")
    (d / "session.txt").write_text("let's begin the experiment\nlet's learn a new skill\nstart here\n"
                                   "move 0.5 0.0 0.3 0 1 0 0\ngo here\nend here\nquit\n")
    _session_store(d / "store.sqlite", demos)
    _session_bag(d / "store.sqlite", d / "session_bag")
    return d


def _session_bag(store_path: Path, out: Path) -> None:
    """The store's session as a ROS 2 bag (``keylfd sessions export --format bag``).

    The input of the import cases.
    """
    pytest.importorskip("rosbags")
    from keylfd.ros.exporter import export_bag
    from keylfd.teach.store import Store

    with Store.open_readonly(store_path) as store:
        export_bag(store, out, teacher="t1", skill="close_box")


def _session_store(path: Path, demos) -> None:
    from keylfd.teach.capture import CapturedKeyframe
    from keylfd.teach.store import Store

    with Store(path) as store:
        session = store.begin_session("t1")
        for demo in list(demos)[:3]:
            demo_id = store.start_demo(session, "t1", "close_box", demo.kind)
            store.commit_demo(demo_id, [
                CapturedKeyframe("go here", kf.action, kf.action, kf.goal,
                                 np.array([0.5, 0, 0.07, 1, 0, 0, 0.0]),
                                 np.array([0.25, 0.25, 0.15]), np.zeros((0, 3), np.float32),
                                 np.zeros((0, 3), np.uint8), 0.0) for kf in demo.keyframes])


# -- the cases ----------------------------------------------------------------------------------------

def _file(name: str, rng: np.random.Generator, p_corrupt: float) -> tuple[str, str | None]:
    """An input file as given or, with probability ``p_corrupt``, a corrupted copy.

    Returns (name, corruption or None).
    """
    if rng.random() >= p_corrupt:
        return name, None
    return name, list(CORRUPTIONS)[int(rng.integers(0, len(CORRUPTIONS)))]


def _value(rng: np.random.Generator, low: float, high: float, p_valid: float = 0.6,
           whole: bool = False) -> str:
    """An option value: log-uniform inside [low, high] with probability ``p_valid``, else anything."""
    if rng.random() < p_valid:
        if whole:
            return str(int(rng.integers(int(low), int(high) + 1)))
        return f"{np.exp(rng.uniform(np.log(low), np.log(high))):.6g}"
    if rng.random() < 0.3:
        return f"{rng.normal(scale=10.0 ** int(rng.integers(-4, 5))):.6g}"
    return NUMBERS[int(rng.integers(0, len(NUMBERS)))]


def _cases() -> list[tuple[str, list[object]]]:
    """(test id, argv) pairs; a (name, corruption) pair in argv stands for an input file."""
    rng = np.random.default_rng(SEED)
    cases: list[tuple[str, list[object]]] = []
    pick = lambda seq: seq[int(rng.integers(0, len(seq)))]  # noqa: E731
    seed = lambda: ["--seed", _value(rng, 0, 2**32 - 1, 0.8, whole=True)] if rng.random() < 0.5 else []  # noqa: E731
    for i in range(4 * SCALE):
        argv = ["learn", _file(pick(["demos.npz", "store.sqlite"]), rng, 0.6), "-o", "OUT/skill.npz",
                "--restarts", _value(rng, 1, 2, 0.8, whole=True), *seed()]
        if rng.random() < 0.3:
            argv += ["--covariance", pick(["full", "diag", "spherical"])]
        cases.append((f"learn{i}", argv))
    for i in range(6 * SCALE):
        argv = ["plan", _file("skill.npz", rng, 0.3)]
        for opt, low, high in (("--v-avg", 1e-3, 0.5), ("--dt", 1e-3, 0.1), ("--angular-speed", 1e-3, 1.3)):
            if rng.random() < 0.6:
                argv += [opt, _value(rng, low, high, 0.7)]
        if rng.random() < 0.6:
            pose = [0.55, 0.0, 0.07, 1.0, 0.0, 0.0, 0.0]
            argv += ["--object-pose",
                     *[_value(rng, 0.1, 1.0, 0.0) if rng.random() < 0.2 else str(v) for v in pose]]
        if rng.random() < 0.7:
            argv += ["-o", "OUT/plan.csv"]
        cases.append((f"plan{i}", argv))
    for i in range(5 * SCALE):
        argv = ["monitor", _file("skill.npz", rng, 0.3),
                _file(pick(["obs.csv", "obs.npy", "obs.npz"]), rng, 0.7)]
        if rng.random() < 0.5:
            argv += ["--threshold",
                     _value(rng, 1.0, 1e4, 0.0) if rng.random() < 0.3 else f"-{_value(rng, 1, 1e4)}"]
        cases.append((f"monitor{i}", argv))
    for i in range(3 * SCALE):
        argv = ["sim", "replay", "--skill", pick(["touch", "close_box"]), _file("traj.csv", rng, 0.75),
                "--settle", _value(rng, 0.01, 0.2, 0.8), *seed()]
        cases.append((f"replay{i}", argv))
    for i in range(3 * SCALE):
        argv = ["teach", "--script", _file("session.txt", rng, 1.0), "--db", "OUT/teach.sqlite", "--no-speak",
                "--skill", "touch", *seed()]
        cases.append((f"teach{i}", argv))
    for i in range(4 * SCALE):
        argv = ["import", _file("session_bag", rng, 0.75), "-o", "OUT/imported.sqlite", "--teacher", "t1",
                "--skill", "close_box"]
        if rng.random() < 0.5:
            argv += ["--tolerance", _value(rng, 1e-3, 1.0, 0.6)]
        if rng.random() < 0.3:
            argv += ["--keyframes-at", *[_value(rng, 0.0, 10.0, 0.7) for _ in range(int(rng.integers(1, 4)))]]
        cases.append((f"import{i}", argv))
    for i in range(2 * SCALE):
        cases.append((f"sessions{i}",
                      ["sessions", pick(["list", "export"]), _file("store.sqlite", rng, 1.0)]))
    for i in range(2 * SCALE):
        cases.append((f"info{i}", ["info", _file("skill.npz", rng, 1.0), *(["--json"] if i % 2 else [])]))
    return cases


CASES = _cases()


def _materialise(argv: list[object], inputs: Path, work: Path, rng: np.random.Generator) -> list[str]:
    """Command-line strings; a (name, corruption) pair becomes a corrupted copy in ``work``'s inputs."""
    out = []
    for a in argv:
        if isinstance(a, tuple):
            name, kind = a
            if kind is None:
                out.append(str(inputs / name))
                continue
            path = work / "in" / f"{kind}_{name}"
            if (inputs / name).is_dir():  # a ROS 2 bag: one of its files corrupted
                shutil.copytree(inputs / name, path)
                files = sorted(p for p in path.iterdir() if p.is_file())
                victim = files[int(rng.integers(0, len(files)))]
                victim.write_bytes(CORRUPTIONS[kind](victim.read_bytes(), rng))
            else:
                path.write_bytes(CORRUPTIONS[kind]((inputs / name).read_bytes(), rng))
            out.append(str(path))
        else:
            out.append(str(a).replace("OUT/", f"{work / 'out'}/"))
    if out[:2] == ["sessions", "export"] and "-o" not in out:
        out += ["-o", str(work / "out" / "demos.npz")]
    return out


@pytest.mark.parametrize("case", range(len(CASES)), ids=[name for name, _ in CASES])
def test_cli_fuzz_case(case, inputs, tmp_path):
    name, argv = CASES[case]
    (tmp_path / "in").mkdir()
    (tmp_path / "out").mkdir()
    args = _materialise(argv, inputs, tmp_path, np.random.default_rng([SEED, case]))
    before = {"inputs": _digests(inputs), "corrupted": _digests(tmp_path / "in")}
    env = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
    res = subprocess.run([sys.executable, "-m", "keylfd.cli", *args], capture_output=True, text=True,
                         errors="replace", timeout=600, preexec_fn=_limit_memory, env=env,
                         cwd=tmp_path / "out", stdin=subprocess.DEVNULL)
    where = f"keylfd {' '.join(args)}\n--- stderr ---\n{res.stderr[-3000:]}"
    # A scripted teaching session may also end with 1: "a script whose commands failed" (issue 13).
    allowed = (0, 1, 2) if name.startswith("teach") else (0, 2)
    assert res.returncode in allowed, where
    assert "Traceback" not in res.stderr and "MemoryError" not in res.stderr, where
    if res.returncode == 2:
        assert res.stderr.strip() and res.stderr.strip().count("\n") == 0, where  # one line
    after = {"inputs": _digests(inputs), "corrupted": _digests(tmp_path / "in")}
    assert after == before, where
