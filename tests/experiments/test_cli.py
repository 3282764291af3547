"""The experiment runner's command line and its scheduler connection: a scheduler address that does
not answer as a Dask scheduler fails within the connection timeout, naming the address and how to
start one; every CLI error is one ``error:`` line with status 2; repeated values are named; the
runner's figures are files, not figures a notebook shows again."""
from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from i2f_tutorial import experiments
from i2f_tutorial.experiments import dof_sweep, executors, profiles
from i2f_tutorial.experiments.__main__ import main

from conftest import TINY_KNOBS

ROOT = Path(__file__).resolve().parents[2]
TINY = profiles.ExperimentConfig(robot="panda", settings=(2,), train_duration=0.8, test_duration=0.4,
                                 inverse=TINY_KNOBS, forward=TINY_KNOBS, estimators=("gip",))
HANG_GUARD_S = 120  # far above every timeout used here: only a hang reaches it


@contextlib.contextmanager
def loopback_server(answer: bytes | None = None, *, close: bool = False, lifetime_s: float = 180.0):
    """A TCP server on 127.0.0.1 that accepts and then sends ``answer`` (None: stays silent) or closes at
    once; it stops on exit, or by itself after ``lifetime_s`` (a bounded loop), closing every socket."""
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)
    srv.settimeout(0.2)
    stop = threading.Event()
    conns: list[socket.socket] = []
    accepted = []

    def serve() -> None:
        end = time.monotonic() + lifetime_s
        while not stop.is_set() and time.monotonic() < end:
            try:
                conn, _ = srv.accept()
            except OSError:  # the accept timeout
                continue
            accepted.append(1)
            if close:
                conn.close()
                continue
            conns.append(conn)
            if answer is not None:
                with contextlib.suppress(OSError):
                    conn.sendall(answer)
        for c in conns:
            c.close()
        srv.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield f"127.0.0.1:{srv.getsockname()[1]}", accepted
    finally:
        stop.set()
        thread.join(10)


def _bounded(call):
    """``call()`` in a thread: its exception (it must raise), or a failure if it is still running after the guard."""
    box = {}

    def target():
        try:
            call()
        except BaseException as err:  # noqa: BLE001 - returned to the test
            box["err"] = err

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(HANG_GUARD_S)
    assert not t.is_alive(), "the connection attempt hangs"
    assert "err" in box, "a bad scheduler was accepted"
    return box["err"]


HTTP = b"HTTP/1.1 400 Bad Request\r\nContent-Type: text/plain\r\nContent-Length: 11\r\n\r\nBad Request"


# ---------------------------------------------------------------------------- the Dask connection
@pytest.mark.parametrize("answer, close, words", [
    (None, False, "sent no Dask handshake within 1 s"),        # a firewall, a TLS port: accepts, never answers
    (HTTP, False, "not Dask's protocol"),                      # the dashboard's HTTP port, or any other service
    (b"\x00" * 8 + b"\x01", False, "not Dask's protocol"),     # a frame length of 0: no handshake fits
    (b"\x10" + b"\x00" * 7 + b"\x01\x00", False, "sent no Dask handshake"),  # a plausible length, then silence
    (None, True, "closed the connection"),                     # accepts and hangs up
])
def test_a_scheduler_address_that_does_not_answer_as_dask_fails_within_the_timeout(monkeypatch, answer, close, words):
    monkeypatch.setattr(executors, "CONNECT_TIMEOUT_S", 1.0)
    with loopback_server(answer, close=close) as (where, accepted):
        err = _bounded(lambda: executors.dask_client(f"dask://{where}").__enter__())
    assert accepted, "the probe reached the server"
    assert isinstance(err, ValueError) and not isinstance(err, MemoryError), repr(err)
    msg = str(err)
    assert f"dask://{where}" in msg and words in msg, msg
    assert "dask-scheduler" in msg and "--scheduler dask://HOST:8786" in msg, msg


def test_the_probe_alone_reads_a_real_schedulers_handshake_and_a_scheduler_without_workers_is_named():
    import logging

    from distributed import LocalCluster

    with LocalCluster(n_workers=0, processes=True, dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        address = cluster.scheduler_address
        executors.probe_scheduler(address, 10.0)  # a real scheduler passes
        with pytest.raises(ValueError, match=rf"scheduler at {address} .*has no worker.*dask-worker {address}"):
            executors.connect_client(address, 1.0)
    for bad in ("inproc://x", "tcp://:1", "tcp://host:port"):
        with pytest.raises(ValueError, match="tcp://HOST:PORT"):
            executors.probe_scheduler(bad, 1.0)


def test_nothing_listening_is_named_with_how_to_start_a_scheduler(monkeypatch, tmp_path):
    with socket.socket() as s:  # a free loopback port, closed again: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(executors, "CONNECT_TIMEOUT_S", 1.0)
    err = _bounded(lambda: dof_sweep.run(config=TINY, scheduler=f"dask://127.0.0.1:{port}", progress=False,
                                         figures=False, out=tmp_path / "x"))
    assert isinstance(err, ValueError), repr(err)
    assert f"dask://127.0.0.1:{port}" in str(err) and "cannot connect" in str(err) and "dask-scheduler" in str(err)
    assert not list((tmp_path / "x").glob("settings/*.json")), "nothing was computed"


# ---------------------------------------------------------------------------- the command line
def _cli_subprocess(args, tmp_path, **env):
    return subprocess.run([sys.executable, "-m", "i2f_tutorial.experiments", *args], capture_output=True, text=True,
                          timeout=HANG_GUARD_S * 2, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT), "I2F_SMOKE": "1", "MPLBACKEND": "Agg",
                               "I2F_CACHE_DIR": str(tmp_path / "cache"), **env})


def _one_error_line(proc, *words):
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in proc.stderr, proc.stderr
    assert all(w in lines[0] for w in words), lines[0]
    assert proc.stdout == "", proc.stdout


def test_cli_bad_inputs_are_one_error_line_with_status_2(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    out = ["--out", str(tmp_path / "out"), "--no-progress"]
    cases = [
        (["dof-sweep", "--knob", "iterations", *out], ["--knob", "NAME=VALUE", "--help"]),
        (["dof-sweep", "--knob", "no_such_knob=3", *out], ["no_such_knob"]),
        (["dof-sweep", "--out", str(a_file), "--no-progress"], [str(a_file), "existing file"]),
        (["dof-sweep", "--dof", "2", "2", *out], ["repeated values", "2 is given 2 times", "once"]),
        (["dof-sweep", "--dof", "two", *out], ["--dof", "two"]),
        (["dof-sweep", "--estimators", "no_such_estimator", *out], ["no_such_estimator", "known estimators"]),
        (["dof-sweep", "--seeds", "3", "3", *out], ["repeated values in seeds", "3 is given 2 times"]),
        (["dof-sweep", "--seeds", "-1", *out], ["seeds", "non-negative"]),
        (["dof-sweep", "--seeds", "99999999999999999999", *out], ["seeds", "up to 4294967295"]),
        (["dof-sweep", "--scheduler", "local:100000", *out], ["local:K", "at most"]),
        (["dof-sweep", "--workers", "0", *out], ["positive integer or 'auto'"]),
        (["dof-sweep", "--scheduler", "ray://x:1", *out], ["dask://HOST:PORT"]),
        (["data-efficiency", "--seconds", "10", "10.0", *out], ["repeated values", "10 is given 2 times"]),
        (["no-such-experiment"], ["invalid choice"]),
        (["dof-sweep", "--no-such-flag"], ["--no-such-flag"]),
    ]
    for args, words in cases:
        _one_error_line(_cli_subprocess(args, tmp_path), *words)
    assert not (tmp_path / "out" / "settings").exists(), "nothing was computed"
    assert a_file.read_text() == "not a folder"


@pytest.mark.parametrize("answer", [None, HTTP])
def test_cli_with_a_scheduler_that_never_answers_or_answers_http(tmp_path, answer):
    with loopback_server(answer) as (where, accepted):
        proc = _cli_subprocess(["dof-sweep", "--dof", "2", "--scheduler", f"dask://{where}", "--no-progress",
                                "--no-figures", "--out", str(tmp_path / "out")], tmp_path)
    assert accepted
    _one_error_line(proc, f"dask://{where}", "dask-scheduler", "--scheduler dask://HOST:8786")
    assert "MemoryError" not in proc.stderr and "EiB" not in proc.stderr


@pytest.mark.parametrize("err, words", [
    (RuntimeError("dask said\nsomething on two lines"), ["error: RuntimeError: dask said something on two lines"]),
    (MemoryError("Unable to allocate 3.07 EiB for an array"), ["error: out of memory: Unable to allocate 3.07 EiB"]),
    (TimeoutError("timed out"), ["error: timed out"]),
    (ConnectionResetError(104, "Connection reset by peer"), ["error:", "Connection reset by peer"]),
    (KeyError("x"), ["error: KeyError: 'x'"]),
])
def test_anything_a_run_raises_is_one_error_line(monkeypatch, capsys, err, words):
    from i2f_tutorial.experiments.base import Experiment

    def boom(self, *a, **k):
        raise err

    monkeypatch.setattr(Experiment, "run", boom)
    assert main(["dof-sweep", "--no-progress"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and all(w in lines[0] for w in words) and captured.out == "", captured.err
    monkeypatch.setenv("I2F_TRACEBACK", "1")
    with pytest.raises(type(err)):
        main(["dof-sweep", "--no-progress"])


def test_an_interrupt_is_left_to_python(monkeypatch):
    from i2f_tutorial.experiments.base import Experiment

    def interrupted(self, *a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(Experiment, "run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        main(["dof-sweep", "--no-progress"])


def test_usage_errors_stay_status_2_as_one_line(capsys):
    with pytest.raises(SystemExit) as e:
        main(["dof-sweep", "--device", "tpu"])
    assert e.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: argument --device") and "--help" in lines[0], lines


# ---------------------------------------------------------------------------- repeated values
@pytest.mark.parametrize("call, words", [
    (lambda out: experiments.run_dof_sweep("smoke", dofs=[2, 2], out=out), r"settings \(the dof values\): 2 is given 2"),
    (lambda out: experiments.run_dof_sweep("smoke", dofs=[3, 2, 3.0], out=out), "3 is given 2 times"),
    (lambda out: experiments.run_data_efficiency("smoke", seconds=(10, 10), out=out), "10 is given 2 times"),
    (lambda out: experiments.run_data_efficiency("smoke", seconds=(10, 10.0), out=out), "10 is given 2 times"),
    (lambda out: experiments.run("dof_sweep", config=TINY, seeds=[1, 1], out=out), r"seeds: 1 is given 2 times"),
    (lambda out: experiments.run("dof_sweep", config=TINY, estimators=["gip", "gip"], out=out),
     r"estimators: 'gip' is given 2"),
    (lambda out: experiments.run("forward_use", "smoke", settings=["data_efficiency:10", "data_efficiency:10.0"], out=out),
     r"'data_efficiency:10' is given 2 times"),
])
def test_repeated_values_are_named(call, words, tmp_path):
    with pytest.raises(ValueError, match=rf"repeated values in .*{words}.*expected distinct values, each .* once") as e:
        call(tmp_path / "out")
    assert "must be distinct" not in str(e.value)
    assert not (tmp_path / "out").exists()


def test_check_distinct_lists_every_repeated_value():
    from i2f_tutorial.experiments.profiles import check_distinct

    check_distinct("seeds", [0, 1, 2])
    with pytest.raises(ValueError, match=r"2 is given 2 times, 5 is given 3 times in \[2, 2, 5, 5, 5\]"):
        check_distinct("x", [2, 2, 5, 5, 5])


# ---------------------------------------------------------------------------- figures
def test_the_runner_closes_the_figures_it_saves(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.close("all")
    run = dof_sweep.run(config=TINY.replace(seeds=(0, 1)), out=tmp_path / "s", progress=False, figures=True)
    assert run.figures and all(Path(p).is_file() for p in run.figures.values())
    for seed_run in run.seed_runs.values():
        assert seed_run.figures and all(Path(p).is_file() for p in seed_run.figures.values())
    assert plt.get_fignums() == [], "an open figure would be shown again in a notebook cell"


def test_seeds_and_local_workers_beyond_what_the_generators_or_machine_take_are_named():
    from i2f_tutorial.experiments import executors as ex

    assert profiles.check_seeds([0, profiles.MAX_SEED]) == (0, profiles.MAX_SEED)
    for bad in (-1, profiles.MAX_SEED + 1, 10**20):
        with pytest.raises(ValueError, match=rf"seeds must be non-negative integers up to {profiles.MAX_SEED}.*{bad}"):
            profiles.check_seeds([bad])
    with pytest.raises(ValueError, match="K must be at most"):
        ex.parse_scheduler("local:100000")
    assert ex.parse_scheduler("local:4") == ("local", 4)
