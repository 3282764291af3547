"""The experiment cache heals itself: checksums, stale temporaries, per-setting locks, the key."""
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import warnings

import numpy as np
import pytest
import torch

from i2f_tutorial import experiments
from i2f_tutorial.experiments import cache, dof_sweep, profiles, scoring

from conftest import TINY_KNOBS
TINY = profiles.ExperimentConfig(robot="panda", settings=(2, 3), train_duration=0.8, test_duration=0.4,
                                 inverse=TINY_KNOBS, forward=TINY_KNOBS)
NUMBERS = ("rmse", "rmse_measured", "rmse_per_joint", "acc_error", "acc_error_clean", "noise_floor")


class Counter:
    """Counts the calls of scoring.fit_estimators (one per computed setting), by DoF."""

    def __init__(self, monkeypatch):
        self.calls = []
        real = scoring.fit_estimators

        def wrapped(robot, train, cfg, **kw):
            self.calls.append(robot.dof)
            return real(robot, train, cfg, **kw)

        monkeypatch.setattr(scoring, "fit_estimators", wrapped)


def _run(folder, **kw):
    return dof_sweep.run(config=kw.pop("config", TINY), out=folder, progress=False, figures=False, **kw)


def _rerun(folder, monkeypatch):
    """Run again, recording the cache's warnings; returns (run, [warning messages], fitted DoFs)."""
    c = Counter(monkeypatch)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run = _run(folder)
    msgs = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    return run, msgs, c.calls


def _dead_pid():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One finished TINY sweep (DoFs 2 and 3), copied by each test that damages it."""
    folder = tmp_path_factory.mktemp("ref") / "run"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run = _run(folder)
    assert not [w for w in caught if "forward_dynamics" in str(w.message)], "scoring must not warn (warn=False)"
    return run


@pytest.fixture
def copy(reference, tmp_path):
    folder = tmp_path / "run"
    shutil.copytree(reference.folder, folder)
    return folder


def _one(folder, pattern):
    (path,) = folder.glob(pattern)
    return path


# ---------------------------------------------------------------------------- checksums
def test_records_carry_checksums(reference):
    folder = reference.folder
    rec = json.loads(_one(folder, "settings/dof2-*.json").read_text())
    files = rec["integrity"]["files"]
    assert set(files) == {f"settings/{_one(folder, 'settings/dof2-*.npz').name}"} | {
        f"models/{_one(folder, 'models/dof2-*').name}/{e}.pt" for e in TINY.estimators}
    assert all(cache.file_sha256(folder / rel) == h for rel, h in files.items())
    res = json.loads((folder / "results.json").read_text())
    assert res["integrity"]["files"] == {"errors.npz": cache.file_sha256(folder / "errors.npz")}
    assert cache.read_verified(folder / "results.json", folder) == (res, None)
    assert reference.results == res


def _truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _flip(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _edit(path, change):
    rec = json.loads(path.read_text())
    change(rec)
    path.write_text(json.dumps(rec, indent=1))


def _edit_json(path):
    _edit(path, lambda rec: rec["estimators"]["gip"].update(rmse=1e-9))  # a "better" number, typed in by hand


DAMAGE = {
    "setting json truncated": ("settings/dof2-*.json", _truncate, "not valid JSON"),
    "setting json edited": ("settings/dof2-*.json", _edit_json, "checksum mismatch (edited by hand"),
    "setting npz corrupt": ("settings/dof2-*.npz", _flip, "checksum mismatch (truncated, corrupt"),
    "model truncated": ("models/dof2-*/gip.pt", _truncate, "checksum mismatch (truncated, corrupt"),
    "model missing": ("models/dof2-*/se.pt", lambda p: p.unlink(), "missing"),
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_a_damaged_setting_is_reported_and_recomputed(damage, copy, reference, monkeypatch):
    pattern, spoil, what = DAMAGE[damage]
    path = _one(copy, pattern)
    spoil(path)
    run, msgs, fitted = _rerun(copy, monkeypatch)
    assert len(msgs) == 1, msgs
    assert str(path) in msgs[0] and what in msgs[0] and "recomputing the setting dof2" in msgs[0]
    assert fitted == [2] and run.computed == [2] and run.loaded == [3] and not run.from_cache
    for block in NUMBERS:  # the same numbers as the undamaged run
        assert run.results[block] == reference.results[block], block
    assert run.load_model("gip", 2).n == 2
    again, msgs, fitted = _rerun(copy, monkeypatch)  # healed: a clean cache hit
    assert again.from_cache and msgs == [] and fitted == []


RESULTS_DAMAGE = {
    "edited": ("results.json", lambda p: _edit(p, lambda r: r["rmse"]["gip"].update({"2": 1e-9})),
               "checksum mismatch (edited by hand"),
    "truncated": ("results.json", _truncate, "not valid JSON"),
    "no checksum": ("results.json", lambda p: _edit(p, lambda r: r.pop("integrity")), "no checksum"),
    "errors.npz corrupt": ("errors.npz", _flip, "checksum mismatch (truncated, corrupt"),
}


@pytest.mark.parametrize("damage", list(RESULTS_DAMAGE))
def test_damaged_results_are_reassembled_from_the_settings(damage, copy, reference, monkeypatch):
    name, spoil, what = RESULTS_DAMAGE[damage]
    before = (copy / name).read_bytes()
    spoil(copy / name)
    assert (copy / name).read_bytes() != before
    run, msgs, fitted = _rerun(copy, monkeypatch)
    assert len(msgs) == 1 and str(copy / name) in msgs[0] and what in msgs[0], msgs
    assert "re-assembling results.json" in msgs[0]
    assert fitted == [] and run.computed == [] and run.loaded == [2, 3] and not run.from_cache
    for block in NUMBERS:
        assert run.results[block] == reference.results[block], block
    assert sorted(run.errors) == sorted(reference.errors)
    assert cache.read_verified(copy / "results.json", copy)[1] is None
    again, msgs, _ = _rerun(copy, monkeypatch)
    assert again.from_cache and msgs == []


# ---------------------------------------------------------------------------- what a killed run leaves
def test_stale_temporaries_and_locks_are_removed_at_the_next_run(copy, monkeypatch):
    dead, live = _dead_pid(), os.getpid()
    model_dir = _one(copy, "models/dof2-*")
    stale = [copy / f".results.json.tmp-{dead}", copy / "settings" / f".dof9-x.npz.tmp-{dead}",
             model_dir / f".gip.pt.tmp-{dead}", copy / "settings" / f".old.json.tmp-{live}"]
    fresh = [copy / "settings" / f".dof9-x.json.tmp-{live}"]  # a live run is writing it: kept
    for p in stale + fresh:
        p.write_bytes(b"half a file")
    old = time.time() - 2 * cache.STALE_TMP_S
    os.utime(stale[-1], (old, old))
    dead_lock = copy / "settings" / "dof9-x.lock"
    dead_lock.write_text(f"{dead} {socket.gethostname()} {time.time()}\n")
    run, msgs, fitted = _rerun(copy, monkeypatch)
    assert run.from_cache and fitted == [] and msgs == []
    assert not any(p.exists() for p in stale + [dead_lock]) and all(p.exists() for p in fresh)


# ---------------------------------------------------------------------------- locks
def _lock_path(folder, setting):
    store = cache.SettingStore(folder, experiments.get_experiment("dof_sweep").cache_config(TINY, "cpu"))
    return store.lock_path(f"dof{setting}", setting)


def test_a_run_waits_for_a_setting_another_run_is_computing(copy, monkeypatch):
    record = _one(copy, "settings/dof2-*.json")
    saved = record.read_bytes()
    record.unlink()
    (copy / "results.json").unlink()
    lock = _lock_path(copy, 2)
    assert lock.name == record.name.replace(".json", ".lock")
    lock.write_text(f"{os.getpid()} {socket.gethostname()} {time.time()}\n")  # a live process holds it

    def other_run_finishes():
        time.sleep(1.5)
        cache.atomic_write_bytes(record, saved)
        lock.unlink()

    t = threading.Thread(target=other_run_finishes)
    t0 = time.perf_counter()
    t.start()
    run, msgs, fitted = _rerun(copy, monkeypatch)
    t.join()
    assert time.perf_counter() - t0 >= 1.4, "the run did not wait for the lock"
    assert fitted == [] and run.computed == [] and run.loaded == [2, 3] and msgs == []
    assert not lock.exists()


def test_a_stale_lock_is_taken_over(tmp_path, monkeypatch):
    folder = tmp_path / "run"
    lock = _lock_path(folder, 2)
    lock.parent.mkdir(parents=True)
    lock.write_text(f"{_dead_pid()} {socket.gethostname()} {time.time()}\n")
    run, msgs, fitted = _rerun(folder, monkeypatch)
    assert fitted == [2, 3] and run.computed == [2, 3] and not lock.exists()


def test_file_lock_waits_times_out_and_never_breaks_a_live_or_foreign_lock(tmp_path):
    path = tmp_path / "x.lock"
    owners = []
    with cache.FileLock(path) as mine:
        assert cache.lock_owner(path)["pid"] == os.getpid() and not mine.waited
        with pytest.raises(TimeoutError, match="still held"):
            cache.FileLock(path, poll_s=0.05, timeout_s=0.2, on_wait=owners.append).acquire()
    assert not path.exists() and owners[0]["pid"] == os.getpid()
    path.write_text(f"{_dead_pid()} another-host {time.time()}\n")  # its pid cannot be checked here
    with pytest.raises(TimeoutError):
        cache.FileLock(path, poll_s=0.05, timeout_s=0.2).acquire()
    path.write_text(f"{_dead_pid()} {socket.gethostname()} {time.time()}\n")
    with cache.FileLock(path, poll_s=0.05, timeout_s=5) as taken:
        assert taken.took_over and not taken.waited
    assert not cache.pid_alive(_dead_pid()) and cache.pid_alive(os.getpid())


def test_a_foreign_lock_is_taken_over_once_its_heartbeat_stops(tmp_path):
    """Another host's lock (a Dask worker elsewhere): live while its holder refreshes its mtime, stale
    REMOTE_STALE_S after the last refresh (the worker died), then taken over and cleaned."""
    path = tmp_path / "y.lock"
    path.write_text(f"{os.getpid()} another-host {time.time()}\n")
    old = time.time() - cache.REMOTE_STALE_S - 5
    os.utime(path, (old, old))  # its heartbeat stopped
    with cache.FileLock(path, poll_s=0.05, timeout_s=5) as taken:
        assert taken.took_over and cache.lock_owner(path)["host"] != "another-host"
    path.write_text(f"{os.getpid()} another-host {time.time()}\n")
    os.utime(path, (old, old))
    assert path in cache.clean_stale(tmp_path) and not path.exists()
    with cache.FileLock(path, heartbeat_s=0.05) as held:  # this holder's heartbeat keeps its lock fresh
        os.utime(path, (old, old))
        deadline = time.time() + 5
        while time.time() - path.stat().st_mtime > 1 and time.time() < deadline:
            time.sleep(0.02)
        assert time.time() - path.stat().st_mtime < 1 and held._content is not None
    assert not path.exists()


SCRIPT = """
import json, sys
from i2f_tutorial.experiments import dof_sweep, profiles
k = dict(n_subset=40, iterations=2, lbfgs_iterations=0)
cfg = profiles.ExperimentConfig(robot="panda", settings=(2, 3), train_duration=0.8, test_duration=0.4,
                                inverse=k, forward=k)
run = dof_sweep.run(config=cfg, out=sys.argv[1], progress=False, figures=False)
print(json.dumps({"computed": run.computed, "loaded": run.loaded}))
"""


def test_two_processes_into_one_folder_compute_each_setting_once(tmp_path):
    folder = tmp_path / "shared"
    procs = [subprocess.Popen([sys.executable, "-c", SCRIPT, str(folder)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [err[-2000:] for _, err in outs]
    runs = [json.loads(out.strip().splitlines()[-1]) for out, _ in outs]
    assert sorted(runs[0]["computed"] + runs[1]["computed"]) == [2, 3], runs
    assert all(sorted(r["computed"] + r["loaded"]) == [2, 3] for r in runs)
    assert not list(folder.rglob("*.lock")) and not list(folder.rglob(".*tmp*"))


# ---------------------------------------------------------------------------- the key
def test_torch_thread_count_is_in_the_cache_key(reference, monkeypatch):
    exp = experiments.get_experiment("dof_sweep")
    key = exp.cache_config(TINY, "cpu")
    assert key["torch_threads"] == torch.get_num_threads() and key["cache_format"] == cache.FORMAT
    assert reference.results["config"]["torch_threads"] == torch.get_num_threads()
    monkeypatch.setattr(torch, "get_num_threads", lambda: key["torch_threads"] + 1)
    other = exp.cache_config(TINY, "cpu")
    assert other["torch_threads"] == key["torch_threads"] + 1 and cache.config_key(other) != cache.config_key(key)


def test_a_setting_saved_without_models_counts_as_unfinished_where_models_are_expected(tmp_path):
    """A version that kept the models of fewer settings left records without them: recompute, silently."""
    from i2f_tutorial.experiments.cache import SettingStore

    store = SettingStore(tmp_path, {"experiment": "x"})
    store.save("s10", 10, {"s": 10}, {"a": np.zeros(3)})
    assert store.load("s10", 10) is not None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert store.load("s10", 10, models=True) is None
    model_dir = store.model_dir("s10", 10)
    model_dir.mkdir(parents=True)
    (model_dir / "gip.pt").write_bytes(b"weights")
    store.save("s10", 10, {"s": 10}, {"a": np.zeros(3)}, model_dir=model_dir)
    assert store.load("s10", 10, models=True)[0] == {"s": 10}
