"""Shared fixtures: the 2014 dataset location (skipped with the reason when it is absent); a
loopback S3 server (moto, started by the tests themselves) for the object-store data directory.

The suite runs in parallel (`make test`: pytest-xdist, `-n auto --dist loadgroup`). Each worker is
its own process with its own session fixtures, so `pytest_collection_modifyitems` below puts the
tests of every module that uses a costly session fixture (`HEAVY_SESSION`) into one xdist group per
fixture, and every module with a module-scoped fixture into a group of its own: each such fixture
is built on one worker only. `materialized_2014` is also shared on disk between the workers (built
once per run under a file lock), so the S3 run of the 2014 study can run on the other worker
beside it (`OWN_GROUP`). The groups start longest first (`FIRST`, then the units with the most
`slow` tests); everything else is spread test by test. Without `-n` the groups are inert."""

from __future__ import annotations

import os
import shutil
import tempfile
import uuid
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from pipelines.paths import dataset_2014_dir

# The pose library's file cache (`robots.reachability.library.cache_dir`) goes to a folder of the
# test runs' own, not the user's ~/.cache; xdist workers and the processes tests start share it
# (entries are written atomically and keyed by everything they depend on).
os.environ.setdefault(
    "PBD_CACHE_DIR", str(Path(tempfile.gettempdir()) / f"crowd-pbd-test-cache-{os.getuid()}"))

# The matrix's local pool (`assets.matrix.LocalPool`) in this process: under `make test` the two
# xdist workers already keep both cores busy, so its spawned processes only add their start-up
# (imports, one reason cache each) to the suite's CPU. The pool itself is tested with the ball
# robot (tests/assets/test_matrix_dask.py) and with the real engine on the 2014 study (the S3 run,
# tests/e2e/test_objectstore_2014.py, sets 2 workers and compares with the local, in-process run).
os.environ.setdefault("PBD_MATRIX_WORKERS", "1")

# Hypothesis' per-example deadline (200 ms) and its "input generation is slow" health check
# measure the machine's load, not the code: on the shared 2-core machine
# test_compose_is_associative missed the deadline by 170 ms and test_compose_with_inverse_is_identity
# drew 3 inputs in 1 s. Every example still runs; only the wall-clock limits are off.
settings.register_profile("crowd-pbd", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("crowd-pbd")


@pytest.fixture(scope="session")
def dataset_2014() -> Path:
    """The 2014 crowd-PbD study folder, from `$CROWD_PBD_2014` or `../shared/datasets/...`."""
    path = dataset_2014_dir()
    if not (path / "seed" / "1" / "Action1.bag").is_file():
        pytest.skip(
            f"the 2014 crowd-PbD dataset is missing at {path} "
            "(set CROWD_PBD_2014 to the folder pr2_pbd_interaction/data of mbforbes/pr2_pbd, branch da)"
        )
    return path


@pytest.fixture(scope="session")
def pr2_fk():
    """Forward kinematics of the PR2's arms, `(arm, q) -> poses` (loaded once per session)."""
    from robots.kinematics import fk, load_robot

    robot = load_robot("pr2")
    return lambda arm, q: fk(robot.arm(arm), q)


@pytest.fixture(scope="session")
def import_plan_2014(dataset_2014: Path, pr2_fk, shared_tmp: Path):
    """The 2014 study's import plan (every envelope), built once per run: tests read it, never
    change it. Under xdist the first worker to ask builds it and pickles it into the run's shared
    folder under a file lock; the other loads it (~0.3 s against ~9 s of CPU for a build, which
    decodes every bag, half of them in a spawned process)."""
    import pickle

    from filelock import FileLock

    saved = shared_tmp / "import_plan_2014.pickle"
    with FileLock(shared_tmp / "import_plan_2014.lock"):
        if saved.exists():
            return pickle.loads(saved.read_bytes())
        from pipelines.importers.crowd2014.importer import build_import

        plan = build_import(dataset_2014, pr2_fk)
        partial = saved.with_suffix(".partial")
        partial.write_bytes(pickle.dumps(plan, protocol=pickle.HIGHEST_PROTOCOL))
        partial.replace(saved)
        return plan


@pytest.fixture(scope="session")
def pbda_study():
    """The simulated PbD+A study (envelopes, sessions), built once per session (seed 0)."""
    from pipelines.simulate.pbda import pbda_events

    return pbda_events()


@pytest.fixture(scope="session")
def materialized_2014(shared_tmp: Path, request: pytest.FixtureRequest) -> Path:
    """A data directory holding the 2014 study's events, as `pbd import` appends them (the
    session's import plan, one batch), and the whole graph materialized by `pbd materialize` (exit
    0: every asset check passed), built once per run: the first xdist worker to ask builds it in
    the run's shared folder under a file lock, the others wait for it and read the same folder
    (the S3 run of the 2014 study, tests/e2e/test_objectstore_2014.py, runs on the other worker and
    compares with it). Tests only read it; a test that writes recordings of it writes them into
    its own folder. The import is not read a second time for it: `pbd import` itself (checksums,
    report, the same append) is tested end to end in tests/e2e/test_import_cli.py."""
    from filelock import FileLock

    data, done = shared_tmp / "pbd2014", shared_tmp / "pbd2014.done"
    with FileLock(shared_tmp / "pbd2014.lock"):
        if not done.exists():
            from pbd.cli import main
            from pipelines.store import Store

            if data.exists():  # left half-built by a worker whose build failed
                shutil.rmtree(data)
            data.mkdir()
            plan = request.getfixturevalue("import_plan_2014")
            with Store(data) as store:
                assert store.append(plan.envelopes).appended == len(plan.envelopes)
            assert main(["materialize", "--data", str(data)]) == 0
            done.touch()
    return data


# --------------------------------------------------------------------------- xdist groups

# Session fixtures that cost more to build twice than an uneven spread of their tests costs:
# fixture -> xdist group. Modules that share a group (directly or through another module) run on
# one worker, one after the other. (`import_plan_2014` is not one: it is built once per run and
# shared on disk like `materialized_2014`, so its readers need not wait on that group's worker.)
HEAVY_SESSION = {
    "materialized_2014": "data2014",
    "materialized_study": "study",
    "web": "web",  # tests/web: three studies of the built-in seeds published
    "editor": "web",  # tests/web: the editor app over the simulated PbD+A study, its execution process
}


# Modules that build their own copy of a heavy fixture's work on purpose, so that it runs beside
# the heavy group on the other worker: module -> xdist group. The S3 run of the 2014 study
# imports and materializes the study itself (its point) and reads `materialized_2014` (shared on
# disk) only afterwards, to compare.
OWN_GROUP = {"tests/e2e/test_objectstore_2014.py": "s3_2014"}


def _module_groups(items: list[pytest.Item]) -> dict[str, str]:
    """Module path -> xdist group name, for the modules that must stay on one worker."""
    parent: dict[str, str] = {}

    def find(x: str) -> str:
        while parent.setdefault(x, x) != x:
            x = parent[x]
        return x

    def union(a: str, b: str) -> None:
        parent[find(a)] = find(b)

    needs: dict[str, set[str]] = {}
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        module = item.nodeid.split("::", 1)[0]
        if module in OWN_GROUP:
            needs.setdefault(module, set()).add("fixture:" + OWN_GROUP[module])
            continue
        for name, defs in info.name2fixturedefs.items():
            if name in HEAVY_SESSION:
                needs.setdefault(module, set()).add("fixture:" + HEAVY_SESSION[name])
            elif defs and defs[-1].scope in ("module", "class", "package"):
                needs.setdefault(module, set()).add("module:" + module)
    for module, keys in needs.items():
        for key in keys:
            union("file:" + module, key)
    # a group is named after its heavy fixture if it has one, else after its (only) module
    names: dict[str, str] = {}
    for key in sorted(parent, key=lambda k: (not k.startswith("fixture:"), k)):
        names.setdefault(find(key), key.split(":", 1)[1])
    return {m: names[find("file:" + m)] for m in needs}


# The order the groups start in on xdist workers (`--no-loadscope-reorder` in the Makefile keeps
# it): the longest first, so that no worker starts the 2014 group late, and the S3 run of the 2014
# study second, so that it starts at once on the other worker. A worker is handed two units at the
# start and keeps them, so a short unit comes between two long ones: the worker of the 2014 group
# is not handed the web group too.
FIRST = ("data2014", "s3_2014", "study", None, None, "web")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not config.pluginmanager.hasplugin("xdist"):
        return  # pytest -p no:xdist: no groups to keep
    groups = _module_groups(items)
    unit: dict[str, str] = {}
    for item in items:
        group = groups.get(item.nodeid.split("::", 1)[0])
        if group:
            item.add_marker(pytest.mark.xdist_group(group))
        unit[item.nodeid] = group or item.nodeid
    if not hasattr(config, "workerinput"):
        return  # one process: the collection's order
    # Longest first among the rest too: the units holding `slow` tests (more of them first) start
    # before the quick ones, which fill the end of the run on both workers; the gaps FIRST leaves
    # (None) take the first quick units.
    slow: dict[str, int] = {}
    for item in items:
        u = unit[item.nodeid]
        slow[u] = slow.get(u, 0) + (item.get_closest_marker("slow") is not None)
    rest = [u for u in dict.fromkeys(unit.values()) if u not in FIRST]
    quick = iter(u for u in rest if not slow[u])
    order: dict[str, int] = {}
    for name in FIRST:
        order.setdefault(name or next(quick, ""), len(order))
    for u in sorted(rest, key=lambda u: -slow[u]):  # stable: as collected within a count
        order.setdefault(u, len(order))
    items.sort(key=lambda it: order[unit[it.nodeid]])


@pytest.fixture(scope="session")
def shared_tmp(tmp_path_factory, request) -> Path:
    """A folder every xdist worker of this run sees (the run's base temp without xdist), for
    once-per-run work done under a `filelock.FileLock` (the pattern of xdist's documentation)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if hasattr(request.config, "workerinput") else base


# --------------------------------------------------------------------------- object store


@pytest.fixture(scope="session")
def local_s3():
    """One moto S3 server on 127.0.0.1 for the session."""
    from pipelines.store.locals3 import LocalS3

    with LocalS3() as server:
        yield server


@pytest.fixture
def s3_env(local_s3, monkeypatch) -> dict[str, str]:
    """Point this test's AWS environment at the local server (and nowhere else)."""
    env = local_s3.environ()
    for k in ("AWS_ENDPOINT_URL_S3", "AWS_PROFILE", "AWS_SESSION_TOKEN", "AWS_REGION"):
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("AWS_SHARED_CREDENTIALS_FILE", "/nonexistent/credentials")
    monkeypatch.setenv("AWS_CONFIG_FILE", "/nonexistent/config")
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    return env


@pytest.fixture
def bucket(local_s3, s3_env) -> str:
    """A fresh bucket on the local server."""
    name = f"pbd-{uuid.uuid4().hex[:12]}"
    local_s3.create_bucket(name)
    return name


@pytest.fixture
def object_keys(local_s3):
    """`object_keys(bucket)`: key -> ETag of every object in a bucket of the local server."""

    def keys(bucket: str) -> dict[str, str]:
        out = {}
        for page in local_s3.client().get_paginator("list_objects_v2").paginate(Bucket=bucket):
            out.update({o["Key"]: o["ETag"] for o in page.get("Contents", [])})
        return out

    return keys


# --------------------------------------------------------------------------- what each test costs

# `PBD_TEST_COSTS=DIR make test` (or pytest): one JSON line per test in DIR/<worker>.jsonl with
# its wall time, the CPU of this process and of its reaped children (set-up and teardown
# included, so a fixture's build is charged to the first test that asks for it), and the main
# thread's wait for a CPU (Linux schedstat), so that wall - CPU - wait is the time it slept or
# waited on a subprocess, a socket or the disk. `python tests/costs.py DIR` ranks them.
_COSTS = os.environ.get("PBD_TEST_COSTS")


def _cost_now() -> tuple[float, float, float, float]:
    import resource
    import time

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    try:  # [ns] on CPU, waiting for a CPU, timeslices (of this thread)
        delay = int(Path("/proc/thread-self/schedstat").read_text().split()[1]) / 1e9
    except (OSError, ValueError, IndexError):
        delay = 0.0
    return (time.perf_counter(), me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime, delay)


if _COSTS:

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None):
        import json

        before = _cost_now()
        yield
        after = _cost_now()
        wall, cpu, children, wait = (a - b for a, b in zip(after, before, strict=True))
        folder = Path(_COSTS)
        folder.mkdir(parents=True, exist_ok=True)
        name = os.environ.get("PYTEST_XDIST_WORKER", "main")
        with (folder / f"{name}.jsonl").open("a") as out:
            out.write(json.dumps({"test": item.nodeid, "wall": round(wall, 3), "cpu": round(cpu, 3),
                                  "children": round(children, 3), "cpu_wait": round(wait, 3)}) + "\n")
