"""Where a study's runs execute (sim_bridge.study.engine) and the fair tuning on top of it
(sim_bridge.study.tuning). Every cluster here is started by the test, on 127.0.0.1, with
no dashboard; every listener is a socket of the test's own on 127.0.0.1."""

from __future__ import annotations

import dataclasses
import operator
import os
import signal
import socket
import statistics
import threading
import time
from collections.abc import Iterator

import msgspec
import pytest
from distributed import LocalCluster
from distributed.comm import get_address_host, get_tcp_server_addresses
from helpers import SCENARIOS, free_port

from protocol.errors import InputError
from protocol.scenario import Scenario, SearchParams, load_scenario
from sim_bridge.study.engine import CONNECT_TIMEOUT_S, DaskEngine, LocalEngine, make_engine
from sim_bridge.study.run import RunOptions, RunResult, run_one
from sim_bridge.study.tuning import (
    SHARED,
    SPACES,
    TuneResult,
    read_tuned,
    space_for,
    tune,
    tune_all,
    write_tuned,
)

OPTS = RunOptions(dt_s=2.0)  # coarse steps: cheap runs, still seeded and still locking


def _cluster(**kw: object) -> LocalCluster:
    return LocalCluster(
        host="127.0.0.1",
        protocol="tcp://",  # a real address, as --cluster gives, not inproc://
        dashboard_address=None,
        # no dashboard, and the scheduler's plain HTTP routes on a free loopback port
        # rather than on 8787, which another cluster on this machine may hold
        scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
        threads_per_worker=1,
        **kw,
    )


@pytest.fixture(scope="module")
def cluster() -> Iterator[LocalCluster]:
    """Two in-process workers; the tasks still cross TCP on loopback, pickled."""
    with _cluster(n_workers=2, processes=False) as c:
        assert c.scheduler_address.startswith("tcp://127.0.0.1:")
        yield c


def test_the_test_cluster_listens_on_loopback_only(cluster):
    servers = [cluster.scheduler, *cluster.workers.values()]
    hosts = {get_address_host(s.listen_address) for s in servers}
    hosts |= {a[0] for s in servers for a in get_tcp_server_addresses(s.http_server)}
    assert hosts == {"127.0.0.1"}


@pytest.fixture(scope="module")
def dask(cluster: LocalCluster) -> Iterator[DaskEngine]:
    with DaskEngine(cluster.scheduler_address) as engine:
        yield engine


@pytest.fixture(scope="module")
def local() -> Iterator[LocalEngine]:
    with LocalEngine(2) as engine:
        yield engine


@pytest.fixture(scope="module")
def near() -> Scenario:
    """The paper's robots, each target within notice of one, 240 s: runs of about a
    second that lock, or not, depending on the seed and the parameters."""
    sc = load_scenario(SCENARIOS / "paper.toml")
    t1, t2 = sc.targets
    return msgspec.structs.replace(
        sc,
        limits=msgspec.structs.replace(sc.limits, max_time_s=240.0),
        targets=[
            msgspec.structs.replace(t1, position_m=(40.0, 40.0, 36.0)),
            msgspec.structs.replace(t2, position_m=(70.0, 38.0, 20.0)),
        ],
    )


def _same(results: list[RunResult]) -> list[RunResult]:
    return [dataclasses.replace(r, compute_s=0.0) for r in results]  # CPU time varies


def _run_tasks(sc: Scenario) -> list[tuple]:
    traced = dataclasses.replace(OPTS, trace_every_s=20.0)
    pairs = [("iabc", 1), ("pso", 2), ("levy", 3), ("lawnmower", 4)]
    return [(sc, m, s, traced if i == 0 else OPTS) for i, (m, s) in enumerate(pairs)]


# --- the engines


def test_dask_and_local_engines_give_the_same_runs(near, local, dask):
    tasks = _run_tasks(near)
    counts = {"local": 0, "dask": 0}

    def tick(name: str):
        return lambda: counts.__setitem__(name, counts[name] + 1)

    here = local.map(run_one, tasks, tick("local"))
    there = dask.map(run_one, tasks, tick("dask"))
    assert counts == {"local": len(tasks), "dask": len(tasks)}
    assert [(r.method, r.seed) for r in here] == [(t[1], t[2]) for t in tasks]
    assert any(r.success for r in here) and here[0].trace  # a run worth comparing
    assert _same(here) == _same(there)


@pytest.mark.parametrize("which", ["local", "dask"])
def test_results_come_in_task_order_with_progress_once_per_task(which, request):
    engine = request.getfixturevalue(which)
    calls: list[int] = []
    tasks = [(2, i) for i in range(12)]
    assert engine.map(operator.pow, tasks, lambda: calls.append(1)) == [2**i for i in range(12)]
    assert len(calls) == len(tasks)
    assert engine.map(operator.add, [(1, 2)]) == [3]  # the engine serves map after map
    assert engine.map(operator.add, [], lambda: calls.append(1)) == []
    assert len(calls) == len(tasks)
    assert engine.workers == 2


@pytest.mark.parametrize("which", ["local", "dask"])
def test_a_failed_task_raises(which, request):
    engine = request.getfixturevalue(which)
    with pytest.raises(ZeroDivisionError):
        engine.map(operator.truediv, [(1, 2), (1, 0), (3, 4)])
    assert engine.map(operator.truediv, [(3, 4)]) == [0.75]  # and the engine goes on


def test_local_workers_leave_ctrl_c_to_the_parent(local):
    assert local.map(signal.getsignal, [(signal.SIGINT,)] * 2) == [signal.SIG_IGN] * 2


def test_make_engine_picks_the_backend(cluster):
    with make_engine(None, 3) as engine:
        assert isinstance(engine, LocalEngine) and engine.workers == 3
        assert engine.describe() == "3 local worker processes"
    with make_engine(None, 0) as engine:  # 0: the CPU count
        assert engine.workers == (os.cpu_count() or 1)
    with make_engine(cluster.scheduler_address, 3) as engine:
        assert isinstance(engine, DaskEngine) and engine.workers == 2
        assert engine.describe() == (
            f"the Dask cluster at {cluster.scheduler_address} (2 worker threads)"
        )


@pytest.fixture
def listener(request) -> Iterator[str]:
    """tcp://127.0.0.1:port of a socket that, per the parameter, answers in another
    protocol, accepts and never speaks, or accepts and hangs up."""
    srv = socket.create_server(("127.0.0.1", 0))
    srv.settimeout(0.1)
    stop = threading.Event()
    held: list[socket.socket] = []

    def serve() -> None:
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
            except TimeoutError:
                continue
            if request.param == "http":
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" * 4)
            if request.param == "hang-up":
                conn.close()
            else:
                held.append(conn)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    finally:
        stop.set()
        thread.join()
        for conn in held:
            conn.close()
        srv.close()


def _refused(address: str, timeout_s: float) -> tuple[str, float]:
    t0 = time.monotonic()
    with pytest.raises(InputError) as exc:
        DaskEngine(address, connect_timeout_s=timeout_s)
    return str(exc.value), time.monotonic() - t0


def test_nothing_listening_is_an_input_error_within_the_connect_timeout():
    address = f"tcp://127.0.0.1:{free_port()}"
    message, took = _refused(address, CONNECT_TIMEOUT_S)
    assert message == f"--cluster {address}: no Dask scheduler answered within 3 s"
    assert took < CONNECT_TIMEOUT_S + 1.5


@pytest.mark.parametrize("listener", ["http", "silent", "hang-up"], indirect=True)
def test_a_peer_that_is_no_scheduler_is_an_input_error(listener):
    message, took = _refused(listener, 1.0)
    assert message.startswith(f"--cluster {listener}: ") and "\n" not in message
    assert took < 2.5  # a silent peer would hold a plain Client forever


@pytest.mark.parametrize("address", ["tcp://127.0.0.1", "127.0.0.1", ""])
def test_an_address_without_a_port_is_an_input_error(address):
    message, took = _refused(address, 1.0)
    assert message.startswith(f"--cluster {address}: not an address of a Dask scheduler")
    assert took < 1.0


def test_a_worker_address_is_not_the_scheduler(cluster):
    worker = next(iter(cluster.scheduler_info["workers"]))
    message, _ = _refused(worker, 1.0)
    assert message == f"--cluster {worker}: that is a Dask Worker, not the cluster's scheduler"


@pytest.mark.slow
def test_a_worker_process_gives_the_same_runs(near, local):
    """As above with the runs in another process, as on a real cluster."""
    tasks = _run_tasks(near)[:2]
    with _cluster(n_workers=1, processes=True) as c, DaskEngine(c.scheduler_address) as dask:
        assert _same(dask.map(run_one, tasks)) == _same(local.map(run_one, tasks))


# --- the tuning


def test_every_space_names_search_params_fields_of_its_kind():
    defaults = SearchParams()
    ints = {"alliance_size", "abc_candidates", "limit"}  # limit: int | None, None by default
    for method, dims in [*SPACES.items(), ("?", SHARED)]:
        names = [d[0] for d in dims]
        assert len(set(names)) == len(names), method
        for name, kind, low, high in dims:
            assert hasattr(defaults, name), (method, name)
            assert kind == ("int" if name in ints else "float"), (method, name)
            assert isinstance(
                getattr(defaults, name), int | None if kind == "int" else float | None
            )
            assert low < high, (method, name)


def test_space_for_applies_the_prescreen_suffix():
    names = lambda m: [d[0] for d in space_for(m)]  # noqa: E731
    assert names("abc+prescreen") == [*names("abc"), "abc_candidates"]
    assert names("iabc+prescreen") == names("iabc")  # it has the draws already
    assert names("iabc+noprescreen") == [n for n in names("iabc") if n != "abc_candidates"]
    assert names("abc+prescreen+solo") == names("abc+prescreen")  # the same knobs, modem off
    assert names("no-such-method") == [d[0] for d in SHARED]
    assert names("bayes") == ["abc_step_m", "alliance_size", "bid_reach_m"]
    assert "limit" in names("iabc") and "pso_inertia" in names("pso")
    assert "abc_step_fraction" not in names("iabc-paper")  # its one-step box is fixed
    assert "step_min_m" in names("levy") and "step_min_m" not in names("lawnmower")


def test_candidates_stay_within_the_scenario_checks(near, local):
    """A scenario whose step_max_m is below the Levy space's top: the proposals follow."""
    base = msgspec.structs.replace(near.search, step_max_m=4.0, abc_step_min_m=3.0)
    sc = msgspec.structs.replace(
        near, search=base, limits=msgspec.structs.replace(near.limits, max_time_s=2.0)
    )
    r = tune(sc, "levy", [1], 4, local, base=base, opts=OPTS)
    assert r.params["step_min_m"] <= 4.0 and r.params["abc_step_m"] >= 3.0


def test_tuned_file_round_trip(tmp_path):
    results = {
        "iabc": TuneResult("iabc", {"abc_step_m": 7.25, "limit": 9}, 86.0, 3, [1, 2]),
        "pso": TuneResult("pso", {"pso_inertia": 0.5}, 120.5, 3, [1, 2], values=[1.0]),
    }
    write_tuned(tmp_path / "tuned.json", results)
    assert read_tuned(tmp_path / "tuned.json") == {
        "iabc": {"abc_step_m": 7.25, "limit": 9},
        "pso": {"pso_inertia": 0.5},
    }


@pytest.mark.parametrize(
    ("text", "says"),
    [
        (None, "cannot read"),
        ("{", "not a tuned-parameters JSON file"),
        ('{"iabc": {}}', 'no "methods" table'),
        ('{"methods": {"iabc": {"value": 1}}}', "method 'iabc' has no \"params\""),
        ('{"methods": {"iabc": {"params": {"abc_stp_m": 1.0}}}}', "abc_stp_m"),
        ('{"methods": {"iabc": {"params": {"limit": 2.5}}}}', "limit"),
        ('{"methods": {"iabc": {"params": {"abc_step_m": NaN}}}}', "not a finite number"),
    ],
)
def test_a_bad_tuned_file_is_an_input_error(tmp_path, text, says):
    path = tmp_path / "tuned.json"
    if text is not None:
        path.write_text(text)
    with pytest.raises(InputError) as exc:
        read_tuned(path)
    assert says in str(exc.value) and "\n" not in str(exc.value)  # the caller names the file


def test_tuning_is_deterministic_and_reports_the_median_of_its_runs(near, local):
    seeds = [1, 2]
    runs: list[int] = []
    first = tune(
        near, "iabc", seeds, 3, local, base=near.search, opts=OPTS, progress=lambda: runs.append(1)
    )
    again = tune(near, "iabc", seeds, 3, local, base=near.search, opts=OPTS)
    assert len(runs) == 3 * len(seeds)  # the budget, one progress call per run
    assert first == again
    assert first.trials == 3 and first.seeds == seeds and len(first.values) == 3
    assert first.value == min(first.values)
    assert list(first.params) == [d[0] for d in space_for("iabc")]
    for name, kind, low, high in space_for("iabc"):
        assert low <= first.params[name] <= high
        assert isinstance(first.params[name], int if kind == "int" else float)
    params = msgspec.structs.replace(near.search, **first.params)
    rerun = local.map(
        run_one, [(near, "iabc", s, dataclasses.replace(OPTS, params=params)) for s in seeds]
    )
    assert statistics.median(r.time_to_all_locked_s for r in rerun) == first.value


@pytest.mark.slow
def test_tune_all_gives_each_method_what_tune_gives_it_alone(near, dask):
    both = tune_all(near, ["iabc", "levy"], [1, 2], 3, dask, base=near.search, opts=OPTS)
    alone = tune(near, "levy", [1, 2], 3, dask, base=near.search, opts=OPTS)
    assert both["levy"] == alone
    assert set(both["iabc"].params) != set(both["levy"].params)  # each its own space
    other = tune(near, "levy", [1, 2], 3, dask, base=near.search, opts=OPTS, sampler_seed=1)
    assert other.params != alone.params  # the sampler seed is what drives the proposals
    placed = tune(near, "levy", [1, 2], 3, dask, base=near.search, opts=OPTS, family="random")
    assert placed.trials == 3 and placed.values != alone.values  # other placements
