"""Benchmark the experiments end to end: wall time per phase, per estimator and per joint, and peak memory.

Runs one or both experiments of a profile (default ``paper``) from scratch into a fresh folder
(never the book's cache) through the same runner as ``python -m i2f_tutorial.experiments``, then
prints, from the timings every setting records (``results.json``'s ``timing`` block):

* per setting: wall time, data simulation, and per estimator the hyperparameter fit and the
  posterior (summed over joints, with the slowest joint), Inverse2Forward (component extraction
  and solves), torque predictions, the noise floor and model saving;
* per experiment and in all: the same phases summed, the figures' time, and the peak resident
  memory: of this process and its largest worker (``ru_maxrss``), and of all of them together
  (sampled every 0.5 s from ``/proc``);
* the load average before and after (the machine may be shared: compare timings taken alike).

Usage::

    python benchmarks/bench_experiments.py                          # both experiments, paper profile
    python benchmarks/bench_experiments.py dof-sweep --settings 5   # one setting
    python benchmarks/bench_experiments.py --profile smoke --json /tmp/bench.json
    python benchmarks/bench_experiments.py --report ~/.cache/i2f-tutorial/dof_sweep/paper-*   # tables of a finished run

``--report`` prints the same tables from experiment folders a run already wrote (the runner records
every setting's phases in ``results.json``), e.g. those a first ``make book`` filled.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover - not on Linux
        return "?"


class _RSSSampler:
    """Peak of the summed resident memory of this process and its children (worker processes), sampled."""

    def __init__(self, every_s: float = 0.5):
        import threading

        self.peak = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(every_s,), daemon=True)

    @staticmethod
    def _tree_rss() -> int:
        pids, total = [os.getpid()], 0
        while pids:
            pid = pids.pop()
            try:
                with open(f"/proc/{pid}/status") as f:
                    total += next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) * 1024
                with open(f"/proc/{pid}/task/{pid}/children") as f:
                    pids.extend(int(c) for c in f.read().split())
            except (OSError, StopIteration, ValueError):
                continue
        return total

    def _run(self, every_s: float) -> None:
        while not self._stop.wait(every_s):
            self.peak = max(self.peak, self._tree_rss())

    def __enter__(self) -> "_RSSSampler":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def _fmt(x: float) -> str:
    return f"{x:7.1f}"


def report(name: str, results: dict, figures_s: float) -> dict:
    """Print the phase table of one experiment's ``results.json``; return its totals (s)."""
    timing = results["timing"]
    estimators = list(results["config"]["estimators"])
    totals = {"wall": 0.0, "data": 0.0, "floor": 0.0, "save": 0.0, "figures": figures_s}
    per_est = {e: {"hyperparameters": 0.0, "posterior": 0.0, "i2f": 0.0, "torques": 0.0, "predict": 0.0}
               for e in estimators}
    print(f"\n== {name}: seconds per phase (hyper = hyperparameter fit, summed over joints [slowest joint]; "
          "post = posterior; i2f = components + solves; tau = torque predictions)")
    head = f"{'setting':>8} {'wall':>7} {'data':>7} " + " ".join(f"{e + ' hyper':>20} {'post':>7} {'i2f':>7} {'tau':>7}"
                                                                  for e in estimators)
    print(head)
    for s, t in timing.items():
        ph = t.get("phases_s", {})
        totals["wall"] += t["wall_s"]
        for k in ("data", "floor", "save"):
            totals[k] += ph.get(k, 0.0)
        cells = []
        for e in estimators:
            et = t[e]
            hyp, post = et.get("hyperparameters_s", []), et.get("posterior_s", [])
            pp = et.get("predict_phases_s", {})
            i2f = pp.get("components", 0.0) + pp.get("solve", 0.0) + pp.get("predict", 0.0)
            per_est[e]["hyperparameters"] += sum(hyp)
            per_est[e]["posterior"] += sum(post)
            per_est[e]["i2f"] += i2f
            per_est[e]["torques"] += pp.get("torques", 0.0)
            cells.append(f"{_fmt(sum(hyp))} [{max(hyp, default=0):5.1f}] {_fmt(sum(post))} {_fmt(i2f)} "
                         f"{_fmt(pp.get('torques', 0.0))}")
        print(f"{s:>8} {_fmt(t['wall_s'])} {_fmt(ph.get('data', 0.0))} " + " ".join(f"{c:>20}" for c in cells))
    print(f"  totals: wall {totals['wall']:.1f} s; data {totals['data']:.1f}; noise floor {totals['floor']:.1f}; "
          f"saving models {totals['save']:.1f}; figures {figures_s:.1f}")
    for e, v in per_est.items():
        print(f"  {e:>6}: " + ", ".join(f"{k} {x:.1f} s" for k, x in v.items()))
    return {"totals": totals, "estimators": per_est}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("experiments", nargs="*", default=["dof-sweep", "data-efficiency"],
                    help="experiment names (default: both of the paper)")
    ap.add_argument("--profile", default="paper", help="profile name (default: paper)")
    ap.add_argument("--settings", nargs="+", type=float, help="only these settings (DoFs or seconds)")
    ap.add_argument("--estimators", nargs="+", help="only these estimators")
    ap.add_argument("--out", help="result folder root (default: a temporary folder, removed afterwards)")
    ap.add_argument("--json", help="also write the timings to this JSON file")
    ap.add_argument("--workers", default=None, help="processes computing settings (default: the profile's)")
    ap.add_argument("--report", nargs="+", metavar="DIR", help="only print the tables of finished experiment folders")
    args = ap.parse_args(argv)
    if args.report:
        for folder in args.report:
            results = json.loads((Path(folder) / "results.json").read_text())
            report(f"{results['experiment']} [{results['profile']}] from {folder}", results, 0.0)
            print(f"  runner wall time of that call: {results['wall_s_this_call']:.1f} s "
                  f"(torch threads per process: {results['config']['torch_threads']})")
        return 0

    import torch

    from i2f_tutorial import experiments

    print(f"load average before: {_load()}; torch threads {torch.get_num_threads()}; profile {args.profile}")
    tmp = None
    root = Path(args.out) if args.out else Path(tmp := tempfile.mkdtemp(prefix="bench-experiments-"))
    out: dict = {"profile": args.profile, "load_before": _load(), "experiments": {}}
    t_all = time.perf_counter()
    try:
        with _RSSSampler() as sampler:
            for name in args.experiments:
                exp = experiments.get_experiment(name)
                settings = None if args.settings is None else [exp.normalize(s) for s in args.settings]
                t0 = time.perf_counter()
                run = exp.run(args.profile, settings=settings, estimators=args.estimators, out=root / exp.name,
                              force=True, progress=True, figures=False,
                              workers=None if args.workers is None else
                              args.workers if args.workers == "auto" else int(args.workers))
                t1 = time.perf_counter()
                figs = exp.plot(run.results, run.errors)
                for fig_name, fig in figs.items():
                    fig.savefig(root / f"{exp.name}-{fig_name}.png", dpi=120)
                figures_s = time.perf_counter() - t1
                entry = report(exp.name, run.results, figures_s)
                entry["elapsed_s"] = t1 - t0 + figures_s
                out["experiments"][exp.name] = entry
                print(f"  elapsed (runner + figures): {entry['elapsed_s']:.1f} s")
    finally:
        if tmp is not None:
            import shutil

            shutil.rmtree(tmp, ignore_errors=True)
    out["elapsed_s"] = time.perf_counter() - t_all
    out["peak_rss_gib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    out["peak_rss_children_gib"] = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2**20
    out["peak_rss_total_gib"] = max(sampler.peak / 2**30, out["peak_rss_gib"])
    out["load_after"] = _load()
    print(f"\nall: {out['elapsed_s'] / 60:.1f} min; peak RSS: {out['peak_rss_total_gib']:.2f} GiB in all "
          f"(sampled every 0.5 s over this process and its workers), {out['peak_rss_gib']:.2f} GiB this process, "
          f"{out['peak_rss_children_gib']:.2f} GiB the largest worker; load average after: {out['load_after']}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
