"""The study's executor: input order, progress and errors on worker processes and on a local Ray instance,
and the reduced study giving the same results on both."""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from keylfd import cli  # noqa: E402
from keylfd.errors import BackendError, DataError  # noqa: E402
from keylfd.study import parallel  # noqa: E402
from keylfd.study.parallel import ProcessBackend, RayBackend, map_tasks  # noqa: E402
from keylfd.study.report.write import write_report  # noqa: E402
from keylfd.study.run import run_study  # noqa: E402
from keylfd.study.trials.benchmark import benchmark_items, run_benchmark_item  # noqa: E402

from _reduced_study import reduced_study_settings  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


def _delayed(item: tuple[int, float]) -> tuple[int, float, int, str | None]:
    """Sleep, then report (index, finish time, worker pid, the worker's MUJOCO_GL)."""
    i, delay = item
    time.sleep(delay)
    return i, time.monotonic(), os.getpid(), os.environ.get("MUJOCO_GL")


#: How long item 0 of :func:`_out_of_order` waits for item 3 before giving up (only a hang reaches it).
WAIT_FOR_LAST = 300.0


def _out_of_order(item: tuple[int, str]) -> tuple[int, float, int, str | None]:
    """Item 0 finishes only after item 3 has (item 3 leaves a file in the directory ``item[1]``).

    So the completion order differs from the input order however busy the machine is, and item 0's
    worker is not item 3's. Reports (index, finish time, worker pid, the worker's MUJOCO_GL).
    """
    i, flags = item
    last = Path(flags) / "3-done"
    if i == 0:
        t0 = time.monotonic()
        while not last.exists() and time.monotonic() - t0 < WAIT_FOR_LAST:  # then _check_order fails
            time.sleep(0.01)
    out = i, time.monotonic(), os.getpid(), os.environ.get("MUJOCO_GL")
    if i == 3:
        last.touch()
    return out


def _fail_on(bad: int, x: int) -> int:
    if x == bad:
        raise DataError(f"item {x}: refused")
    return x


# Later items are quicker: run one at a time, they still finish in input order.
DELAYED = [(0, 2.0), (1, 0.5), (2, 0.1), (3, 0.0)]


def _out_of_order_items(tmp_path) -> list[tuple[int, str]]:
    return [(i, str(tmp_path)) for i in range(4)]


@pytest.fixture(scope="module")
def ray_backend():
    pytest.importorskip("ray", reason="the Ray backend needs the optional extra keylfd[ray]")
    import ray
    import ray.cloudpickle

    if ray.is_initialized():
        pytest.skip(reason="another Ray connection is open in this process; the test needs its own instance")
    # Ray workers do not have the tests directory on sys.path: ship this module's functions by value.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    backend = RayBackend("auto", num_cpus=2)
    yield backend
    backend.close()
    assert not ray.is_initialized()


def _check_order(results: list, parent_pid: int) -> None:
    assert [r[0] for r in results] == [0, 1, 2, 3]
    finish = [r[1] for r in results]
    assert finish[3] < finish[0], "the reordering was not exercised"
    pids = {r[2] for r in results}
    assert parent_pid not in pids and len(pids) == 2
    assert all(r[3] == "egl" for r in results)


def test_processes_keep_input_order(tmp_path):
    _check_order(map_tasks(_out_of_order, _out_of_order_items(tmp_path), jobs=2), os.getpid())


def test_ray_keeps_input_order(ray_backend, tmp_path):
    _check_order(map_tasks(_out_of_order, _out_of_order_items(tmp_path), jobs=2, backend=ray_backend),
                 os.getpid())


def test_ray_jobs_bounds_tasks_in_flight(ray_backend):
    # One task at a time: every task starts after the previous one finished, so finish times ascend
    # although later items are quicker.
    results = map_tasks(_delayed, DELAYED, jobs=1, backend=ray_backend)
    finish = [r[1] for r in results]
    assert [r[0] for r in results] == [0, 1, 2, 3] and finish == sorted(finish)


def _parent_mark(_: int) -> object:
    return globals().get("_PARENT_MARK")


def test_process_workers_do_not_inherit_the_callers_memory(monkeypatch):
    # State set in the parent after import (as an EGL context would be) must not reach the workers:
    # a forked child would see the mark, a forkserver or spawn child imports this module afresh.
    monkeypatch.setitem(globals(), "_PARENT_MARK", os.getpid())
    assert map_tasks(_parent_mark, [0, 1], jobs=2) == [None, None]
    assert map_tasks(_parent_mark, [0], jobs=1) == [os.getpid()]  # in-process: sees it


def test_in_process_for_one_job():
    results = map_tasks(_delayed, DELAYED[2:], jobs=1)
    assert [r[0] for r in results] == [2, 3] and {r[2] for r in results} == {os.getpid()}
    assert map_tasks(_delayed, [], jobs=2) == []


@pytest.mark.parametrize("which", ["processes", "ray"])
def test_progress_bar_counts_every_task(which, request, capsys):
    backend = ProcessBackend() if which == "processes" else request.getfixturevalue("ray_backend")
    out = map_tasks(functools.partial(_fail_on, -1), range(5), jobs=2, label="squares here", progress=True,
                    backend=backend)
    assert out == [0, 1, 2, 3, 4]
    printed = capsys.readouterr().out
    assert "squares here" in printed and "5/5" in printed


@pytest.mark.parametrize("which", ["processes", "ray"])
def test_user_error_in_a_task_surfaces_as_itself(which, request):
    backend = ProcessBackend() if which == "processes" else request.getfixturevalue("ray_backend")
    with pytest.raises(DataError, match="item 2: refused") as info:
        map_tasks(functools.partial(_fail_on, 2), range(4), jobs=2, backend=backend)
    assert type(info.value) is DataError


def test_missing_ray_is_one_clear_error(monkeypatch, tmp_path, capsys):
    monkeypatch.delenv("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", raising=False)
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(BackendError, match=r"pip install 'keylfd\[ray\]'"):
        RayBackend("auto")
    assert cli.main(["study", "--quick", "--ray", "auto", "--out", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "keylfd[ray]" in err and "Traceback" not in err


def test_bad_addresses_are_clear_errors(monkeypatch):
    pytest.importorskip("ray", reason="the Ray backend needs the optional extra keylfd[ray]")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setattr(parallel, "CONNECT_TIMEOUT", 2.0)
    for bad in ("cluster-without-port", "127.0.0.1:notaport", "127.0.0.1:70000"):
        with pytest.raises(BackendError, match="expected 'auto', 'HOST:PORT'"):
            RayBackend(bad)
    import ray

    def init(*args, **kwargs):  # ray.init would retry an unreachable address for minutes
        pytest.fail("ray.init was called for an address nothing listens on")

    monkeypatch.setattr(ray, "init", init)
    with pytest.raises(BackendError, match="no Ray cluster reachable at 127.0.0.1:1"):
        RayBackend("127.0.0.1:1")  # nothing listens on port 1: refused before Ray is asked
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:1")  # 'auto' follows RAY_ADDRESS like ray.init does
    with pytest.raises(BackendError, match="127.0.0.1:1"):
        RayBackend("auto")


_CLIENT = """
import functools, json, operator, sys
from keylfd.study.parallel import RayBackend, map_tasks
backend = RayBackend(sys.argv[1])
values = map_tasks(functools.partial(operator.mul, 3), range(4), backend=backend)
print(json.dumps([values, backend.workers(None)]))
backend.close()
"""


def test_ray_address_joins_a_running_cluster(ray_backend):
    import ray

    address = ray.get_runtime_context().gcs_address
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_ADDRESS",
                                                            "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER")}
    done = subprocess.run([sys.executable, "-c", _CLIENT, address], env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout.strip().splitlines()[-1]) == [[0, 3, 6, 9], 2]  # the fixture's 2 CPUs
    assert ray.is_initialized()  # the joining driver's close() left the cluster running


def test_cli_has_the_ray_option():
    args = cli.build_parser().parse_args(["study", "--quick", "--ray", "auto"])
    assert args.ray == "auto"
    assert cli.build_parser().parse_args(["study"]).ray is None


def test_ray_and_processes_give_the_same_study(ray_backend, reduced_study, tmp_path):
    # The reduced study on worker processes is the session's shared one (tests/conftest.py); the monitoring
    # benchmark, which it leaves out, has its own Ray check below.
    out, on_processes = reduced_study
    config, profiles = reduced_study_settings()
    on_ray = run_study(config, tmp_path / "ray", jobs=2, progress=False, profiles=profiles,
                       backend=ray_backend)
    assert on_ray.results == on_processes.results
    write_report(on_ray.results, tmp_path / "ray")
    a, b = ((d / "results.json").read_bytes() for d in (out, tmp_path / "ray"))
    assert a == b
    entry = json.loads(a)["skills"]["close_box"]
    assert len(entry["executions"]) == len(profiles) * config.n_trials  # every trial really ran
    assert [lg.teacher for lg in on_ray.logs] == [lg.teacher for lg in on_processes.logs]


def test_ray_and_processes_give_the_same_benchmark_executions(ray_backend):
    # A study's monitoring benchmark maps run_benchmark_item over its items (run_benchmark); two of them,
    # an expert run and a failure variant, on Ray and on worker processes.
    at_pose_1 = [i for i in benchmark_items(["close_box"], seed=5) if i[1] == 1]
    items = [next(i for i in at_pose_1 if i[3] == v) for v in ("expert", "low_arc")]
    on_ray = map_tasks(run_benchmark_item, items, jobs=2, backend=ray_backend)
    on_processes = map_tasks(run_benchmark_item, items, jobs=2)
    for r, p in zip(on_ray, on_processes, strict=True):
        assert (r.skill, r.pose, r.index, r.variant, r.success, r.quantities) == \
            (p.skill, p.pose, p.index, p.variant, p.success, p.quantities)
        np.testing.assert_array_equal(r.observations, p.observations)
        assert len(r.observations) >= 1
