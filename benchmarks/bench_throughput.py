"""Inverse2Forward throughput: states/s of forward dynamics from a learned GP at N = 10,000 (issue 26).

For the 5-DoF PANDA (chapter 6's ``dof_sweep:5`` data: 100 s at 100 Hz, 0.01 N·m noise, the paper
profile's seeds) and the GIP and SE inverse-dynamics models, this prints the states per second of

* ``forward_dynamics``: :func:`i2f_tutorial.inverse2forward.forward_dynamics` on the model (today's
  path: the model's structured components, then the checked solve with its report);
* ``compiled``: :meth:`CompiledForward.predict <i2f_tutorial.inverse2forward.CompiledForward.predict>`
  of :func:`~i2f_tutorial.inverse2forward.compile_forward` (the lean path, singular rows NaN), and the
  same with the singular-value test off (``rcond=0``);
* Pinocchio's ABA (``robot.forward_dynamics``) on the same states,

each the best of ``--repeats`` runs (interleaved) on ``--states`` test states, with the largest difference between
the compiled and today's accelerations. With ``--baseline DIR`` the same benchmark of another checkout
(``DIR/benchmarks/bench_throughput.py`` on ``DIR``'s library, e.g. the main branch) runs first, in the
same run, and the last lines compare the compiled paths with it (issue 26's targets: GIP >= 50,000
states/s at N = 10,000 and 5 DoF, SE twice the baseline). Throughput does not depend on the hyperparameter values, so the
models are fitted with small knobs and cached in ``--cache`` (``model.save``/``load``). One thread
(``torch.set_num_threads(1)`` and one BLAS thread) unless ``--threads``; the load average is printed
because the machine may be shared.

Usage::

    python benchmarks/bench_throughput.py                 # N = 10,000, 10,000 states
    python benchmarks/bench_throughput.py --seconds 20 --states 2000
    python benchmarks/bench_throughput.py --baseline /work/main   # today's (main's) figures first
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

#: The hyperparameter knobs of the cached models (small: the figures here do not depend on them).
KNOBS = dict(n_subset=500, iterations=30, lr=0.1, lbfgs_iterations=10, seed=0, keep_cholesky=False)


def setup_data(robot_name: str, seconds: float):
    """``(robot, train, test)`` as chapter 6's sources build them (the paper profile's data sets)."""
    from i2f_tutorial import data, robots
    from i2f_tutorial.experiments.profiles import get_profile

    exp = "dof_sweep" if robot_name.startswith("panda") else "data_efficiency"
    cfg = get_profile("paper").experiment(exp)
    robot = robots.load("panda", dof=int(robot_name[5:])) if robot_name.startswith("panda") else robots.load("ur10")
    kw = dict(rate=cfg.rate, cutoff=cfg.cutoff, noise_std=cfg.noise_std, amplitude=cfg.amplitude)
    train = data.simulate(robot, seconds, seed=cfg.train_seed, **kw)
    test = data.simulate(robot, cfg.test_duration, seed=cfg.test_seed, **kw)
    return robot, train, test


def fitted(robot_name: str, kernel: str, seconds: float, cache: Path):
    """The InverseDynamicsGP of ``kernel`` on ``seconds`` of the setup's data, from ``cache`` or fitted (and saved)."""
    from i2f_tutorial.models import InverseDynamicsGP

    robot, train, test = setup_data(robot_name, seconds)
    path = Path(cache) / f"{robot_name}-{kernel}-{seconds:g}s-{'-'.join(f'{k}{v}' for k, v in KNOBS.items())}.pt"
    if path.exists():
        return robot, InverseDynamicsGP.load(path, robot), train, test
    t0 = time.perf_counter()
    model = InverseDynamicsGP(robot, kernel, progress=False, **KNOBS).fit(train)
    print(f"# fitted {robot_name} {kernel} on N = {len(train)} in {time.perf_counter() - t0:.0f} s -> {path}", flush=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    model.save(path)
    return robot, model, train, test


def best_of(fns: list, repeats: int) -> list[float]:
    """The shortest wall time of ``repeats`` calls of each of ``fns``, s, the calls interleaved (on a
    shared machine every function then meets the same load)."""
    out = [float("inf")] * len(fns)
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            out[i] = min(out[i], time.perf_counter() - t0)
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=100.0, help="training seconds at 100 Hz (N = 100 x seconds)")
    p.add_argument("--states", type=int, default=10_000, help="test states per run")
    p.add_argument("--kernels", nargs="+", default=["gip", "se"], choices=["gip", "se"])
    p.add_argument("--robot", default="panda5", help="panda<dof> or ur10")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--threads", type=int, default=1, help="torch and BLAS threads")
    p.add_argument("--cache", default="/tmp/i2f-bench-models")
    p.add_argument("--baseline", default=None, help="another checkout whose bench_throughput.py runs first")
    args = p.parse_args(argv)
    base = _baseline(args, sys.argv[1:] if argv is None else list(argv)) if args.baseline else {}
    import numpy as np
    import torch
    from threadpoolctl import threadpool_limits

    from i2f_tutorial import inverse2forward

    torch.set_num_threads(args.threads)
    cmd = " ".join(["python", f"benchmarks/{Path(__file__).name}"] + (sys.argv[1:] if argv is None else list(argv)))
    rows = []
    with threadpool_limits(args.threads):
        for kernel in args.kernels:
            robot, model, train, test = fitted(args.robot, kernel, args.seconds, Path(args.cache))
            reps = max(1, -(-args.states // len(test)))
            q, qd, tau = (np.tile(a, (reps, 1))[:args.states] for a in (test.q, test.qd, test.tau))
            t0 = time.perf_counter()
            fast = inverse2forward.compile_forward(model)
            compile_s = time.perf_counter() - t0
            fast0 = inverse2forward.compile_forward(model, rcond=0.0)
            inverse2forward.forward_dynamics(model, q[:10], qd[:10], tau[:10], warn=False)  # builds the memos
            ref = inverse2forward.forward_dynamics(model, q, qd, tau, warn=False)
            mine = fast.predict(q, qd, tau)
            ok = np.isfinite(mine).all(axis=1)
            gap = float(np.max(np.abs(mine[ok] - ref[ok]) / np.maximum(1.0, np.abs(ref[ok]))))
            s_today, s_fast, s_fast0, s_aba = best_of([
                lambda: inverse2forward.forward_dynamics(model, q, qd, tau, warn=False),
                lambda: fast.predict(q, qd, tau), lambda: fast0.predict(q, qd, tau),
                lambda: robot.forward_dynamics(q, qd, tau)], args.repeats)
            rows.append((kernel, len(train), len(q), len(q) / s_today, len(q) / s_fast, len(q) / s_fast0, len(q) / s_aba,
                         gap, int((~ok).sum()), compile_s))
    print(f"$ {cmd}")
    print(f"{args.robot}, N = {rows[0][1]}, {rows[0][2]} test states (chapter 6's test trajectory, repeated), "
          f"float64, {args.threads} thread(s), best of {args.repeats}; load average {os.getloadavg()} "
          "(a shared 2-core machine)")
    print(f"{'kernel':>6} {'forward_dynamics st/s':>21} {'compiled st/s':>13} {'compiled rcond=0':>16} {'ABA st/s':>9} "
          f"{'speed-up':>8} {'max rel gap':>11} {'NaN rows':>8} {'compile s':>9}")
    for k, N, T, a, b, c, d, gap, nan, cs in rows:
        print(f"{k:>6} {a:>21,.0f} {b:>13,.0f} {c:>16,.0f} {d:>9,.0f} {b / a:>7.1f}x {gap:>11.1e} {nan:>8} {cs:>9.2f}")
    for k, _, _, _, b, _, d, *_ in rows:
        if k in base:
            goal = f">= 50,000: {'met' if b >= 50_000 else 'NOT met'}" if k == "gip" else \
                f"x2: {'met' if b >= 2 * base[k] else 'NOT met'}"
            print(f"target {k}: compiled {b:,.0f} states/s against the baseline's {base[k]:,.0f} ({b / base[k]:.2f}x; "
                  f"{goal}); Pinocchio's ABA {d:,.0f} states/s")


def _baseline(args, argv: list) -> dict:
    """Run ``args.baseline``'s bench_throughput.py with the same arguments; print its output; its compiled states/s."""
    root = Path(args.baseline).resolve()
    rest = [a for i, a in enumerate(argv) if a != "--baseline" and (i == 0 or argv[i - 1] != "--baseline")
            and not a.startswith("--baseline=")]
    cmd = [sys.executable, str(root / "benchmarks" / "bench_throughput.py"), *rest]
    env = dict(os.environ, PYTHONPATH=str(root), PYTHONDONTWRITEBYTECODE="1")  # leave the other checkout as it is
    print(f"# baseline: PYTHONPATH={root} {' '.join(cmd[1:])}", flush=True)
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    print("\n".join("  | " + line for line in out.splitlines()), flush=True)
    found = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) > 3 and parts[0] in ("gip", "se"):
            found[parts[0]] = float(parts[2].replace(",", ""))
    return found


if __name__ == "__main__":
    main()
