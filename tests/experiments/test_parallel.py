"""Parallel settings of the experiment runner (experiments.executors, experiments.jobs): the worker count, what can be sent to
workers, bit-identical numbers against the serial runner, user kernels in the workers, and no orphan workers."""
import math

import numpy as np
import pytest
import torch

from conftest import TINY_KNOBS_LBFGS as TINY_KNOBS
from i2f_tutorial.experiments import dof_sweep, executors, jobs, profiles
from i2f_tutorial.experiments.__main__ import main
from i2f_tutorial.kernels import SEKernel


TINY = profiles.ExperimentConfig(robot="panda", settings=(2, 3), train_duration=0.8, test_duration=0.4,
                                 inverse=TINY_KNOBS, forward=TINY_KNOBS, estimators=("se_fd", "gip"))


# ---------------------------------------------------------------------------- parallel settings
def test_resolve_workers():
    assert executors.resolve_workers(3, "cpu") == 3 and executors.resolve_workers(3, "cuda") == 1
    assert executors.resolve_workers("auto", "cpu") >= 1
    for bad in (0, -1, 1.5, "two", True):
        with pytest.raises(ValueError, match="workers must be"):
            executors.resolve_workers(bad, "cpu")
    assert profiles.get_profile("paper").workers == "auto" and profiles.get_profile("smoke").workers == 1


def test_the_cli_checks_workers(capsys):
    with pytest.raises(SystemExit):
        main(["dof-sweep", "--workers", "0"])
    assert "positive integer or 'auto'" in capsys.readouterr().err


def test_what_cannot_be_sent_to_workers_is_named():
    from i2f_tutorial.estimators import Estimator, get_estimator

    assert jobs.can_send(dof_sweep.DOF_SWEEP, [get_estimator("gip")]) is None
    lam = Estimator("lam", label="L", color="k", dynamics="inverse", kernel=lambda n: SEKernel(3 * n))
    assert "pickle" in jobs.can_send(dof_sweep.DOF_SWEEP, [lam]) or "__main__" in jobs.can_send(
        dof_sweep.DOF_SWEEP, [lam])


def test_parallel_settings_equal_the_serial_ones_with_one_thread(tmp_path):
    """Two worker processes, one thread each, give bit-identical numbers to the serial runner with one thread."""
    par = dof_sweep.run(config=TINY, out=tmp_path / "par", progress=False, figures=False, workers=2)
    assert sorted(par.computed) == [2, 3] and par.results["config"]["torch_threads"] == jobs.WORKER_THREADS
    threads = torch.get_num_threads()
    torch.set_num_threads(jobs.WORKER_THREADS)
    try:
        ser = dof_sweep.run(config=TINY, out=tmp_path / "ser", progress=False, figures=False, workers=1)
    finally:
        torch.set_num_threads(threads)
    assert ser.results["key"] == par.results["key"], "same thread count, same cache key"
    for block in ("rmse", "acc_error", "noise_floor"):
        assert ser.results[block] == par.results[block], block
    for k, v in ser.errors.items():
        np.testing.assert_array_equal(par.errors[k], v)
    again = dof_sweep.run(config=TINY, out=tmp_path / "par", progress=False, figures=False, workers=2)
    assert again.from_cache and again.computed == []


class _UserSE(SEKernel):
    """A user's kernel class, registered at run time (it must reach the worker processes)."""

    @classmethod
    def for_joint(cls, robot, x, y, *, chunk=2**22):
        return cls(x.shape[-1], target_std=float(y.std()), lengthscale=2.0).to(x.device)


def test_a_user_kernel_and_estimator_registered_at_run_time_reach_the_workers(tmp_path):
    from i2f_tutorial import estimators, kernels

    kernels.register_kernel("user_se", _UserSE)
    estimators.register_estimator(estimators.Estimator("user_se", label="user SE", color="#8c564b",
                                                       dynamics="inverse", kernel="user_se"))
    try:
        run = dof_sweep.run(config=TINY.replace(estimators=("user_se",)), out=tmp_path / "u", progress=False,
                            figures=False, workers=2)
        assert sorted(run.computed) == [2, 3] and math.isfinite(run.results["rmse"]["user_se"]["3"])
    finally:
        del estimators.ESTIMATORS["user_se"], kernels.KERNELS["user_se"]


def test_killing_a_parallel_run_ends_its_workers(tmp_path):
    """SIGKILL of the runner: its workers end too (no orphan keeps computing), and a rerun resumes."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "k"
    code = ("from i2f_tutorial.experiments import dof_sweep, profiles\n"
            f"cfg = profiles.ExperimentConfig(robot='panda', settings=(2, 3), train_duration=30.0, test_duration=0.4,"
            f" inverse=dict(n_subset=600, iterations=400, lbfgs_iterations=0), forward=dict(n_subset=40, iterations=2,"
            f" lbfgs_iterations=0), estimators=('gip',))\n"
            f"dof_sweep.run(config=cfg, out={str(out)!r}, progress=False, figures=False, workers=2)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    try:
        deadline = time.time() + 120
        children: list[int] = []
        while time.time() < deadline and len(children) < 2:  # wait until both workers run
            time.sleep(0.5)
            try:
                children = [int(c) for c in open(f"/proc/{proc.pid}/task/{proc.pid}/children").read().split()]
            except OSError:
                break
            children = [c for c in children if "spawn_main" in open(f"/proc/{c}/cmdline").read()]
        assert len(children) >= 2, "the run did not start its workers"
        time.sleep(2)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        deadline = time.time() + 30
        while time.time() < deadline and any(os.path.exists(f"/proc/{c}") and
                                             open(f"/proc/{c}/stat").read().split()[2] != "Z" for c in children):
            time.sleep(0.2)
        alive = [c for c in children if os.path.exists(f"/proc/{c}") and open(f"/proc/{c}/stat").read().split()[2] != "Z"]
        assert not alive, f"workers {alive} kept running after their parent was killed"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
