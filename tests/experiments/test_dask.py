"""Study grids on Dask: a LocalCluster gives the serial numbers, a killed worker loses nothing, bad
schedulers are named (smoke sizes)."""
from __future__ import annotations

import logging
import os
import signal
import threading
import time

import numpy as np
import pytest
import torch

from i2f_tutorial.experiments import dof_sweep, executors, profiles
from i2f_tutorial.experiments.__main__ import main

from conftest import TINY_KNOBS_LBFGS as TINY_KNOBS
TINY = profiles.ExperimentConfig(robot="panda", settings=(2, 3), train_duration=0.8, test_duration=0.4,
                                 inverse=TINY_KNOBS, forward=TINY_KNOBS, estimators=("se_fd", "gip"))
# long enough per setting (a few seconds) that a worker can be killed while it computes one
SLOW = TINY.replace(train_duration=3.0, inverse=dict(n_subset=200, iterations=100, lbfgs_iterations=0),
                    estimators=("gip",))


def _serial(cfg, out):
    """The serial runner with one torch thread, as every Dask task uses (same cache key)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(executors.WORKER_THREADS)
    try:
        return dof_sweep.run(config=cfg, out=out, progress=False, figures=False, workers=1)
    finally:
        torch.set_num_threads(threads)


def _same_numbers(a, b):
    assert a.results["key"] == b.results["key"], "one torch thread either way: the same cache key"
    for block in ("rmse", "acc_error", "acc_error_clean", "noise_floor"):
        assert a.results[block] == b.results[block], block
    assert a.errors.keys() == b.errors.keys()
    for k, v in b.errors.items():
        np.testing.assert_array_equal(a.errors[k], v)


def test_scheduler_forms_are_parsed_and_bad_ones_named(capsys):
    assert executors.parse_scheduler(None) == ("processes", None)
    assert executors.parse_scheduler("processes") == ("processes", None)
    assert executors.parse_scheduler("local:3") == ("local", 3)
    assert executors.parse_scheduler("dask://10.0.0.5:8786") == ("dask", "tcp://10.0.0.5:8786")
    assert executors.parse_scheduler("tcp://head-node:8786") == ("dask", "tcp://head-node:8786")
    for bad in ("local:0", "local", "dask://host", "dask://host:99999", "ray://host:1", "", 3):
        with pytest.raises(ValueError, match="local:K"):
            executors.parse_scheduler(bad)
    with pytest.raises(ValueError, match="scheduler must be one of"):
        dof_sweep.run(config=TINY, scheduler="cluster", progress=False)
    assert main(["dof-sweep", "--scheduler", "somewhere"]) == 2
    assert "dask://HOST:PORT" in capsys.readouterr().err


def test_an_unreachable_scheduler_fails_fast_naming_it(tmp_path, monkeypatch):
    monkeypatch.setattr(executors, "CONNECT_TIMEOUT_S", 2.0)
    with pytest.raises(ValueError, match=r"cannot reach the Dask scheduler at dask://127\.0\.0\.1:9 "):
        dof_sweep.run(config=TINY, out=tmp_path / "x", scheduler="dask://127.0.0.1:9", progress=False, figures=False)
    assert not list((tmp_path / "x").glob("settings/*.json")), "nothing was computed"


def test_a_local_cluster_gives_the_serial_numbers(tmp_path):
    run = dof_sweep.run(config=TINY, out=tmp_path / "dask", scheduler="local:2", progress=False, figures=False)
    assert sorted(run.computed) == [2, 3] and run.results["config"]["torch_threads"] == executors.WORKER_THREADS
    _same_numbers(run, _serial(TINY, tmp_path / "ser"))
    again = dof_sweep.run(config=TINY, out=tmp_path / "dask", scheduler="local:2", progress=False, figures=False)
    assert again.from_cache and again.computed == []


def test_a_worker_killed_while_it_computes_is_replaced_and_nothing_is_lost(tmp_path):
    """SIGKILL of the Dask worker that holds a setting: Dask reschedules the task, the new attempt takes
    over the dead worker's stale lock, and the study completes with the serial numbers."""
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        address = cluster.scheduler_address.replace("tcp://", "dask://")
        outcome: dict = {}

        def study() -> None:
            try:
                outcome["run"] = dof_sweep.run(config=SLOW, out=tmp_path / "dask", scheduler=address, progress=False,
                                               figures=False)
            except BaseException as err:  # noqa: BLE001 - reported by the assertion below
                outcome["error"] = err

        thread = threading.Thread(target=study)
        thread.start()
        victim = None
        deadline = time.time() + 120
        while victim is None and time.time() < deadline and thread.is_alive():
            time.sleep(0.2)
            busy = {w: [k for k in keys if str(k).startswith("i2f-")] for w, keys in client.processing().items()}
            victim = next((w for w, keys in busy.items() if keys), None)
        assert victim is not None, "no setting was seen running on a worker"
        time.sleep(1.5)  # well inside the setting's computation (it holds the lock now)
        pid = client.run(os.getpid, workers=[victim])[victim]
        os.kill(pid, signal.SIGKILL)
        thread.join(300)
        assert not thread.is_alive(), "the study did not finish after the worker was killed"
        assert "error" not in outcome, outcome.get("error")
        run = outcome["run"]
    assert sorted(run.computed) == [2, 3]
    _same_numbers(run, _serial(SLOW, tmp_path / "ser"))
