"""The book's cold build: wall time per chapter, per experiment and per phase, and peak memory.

``--cold OUT`` runs what a new reader's ``make book`` runs after the install: every experiment run of the
chapters in one pool of workers (``python -m i2f_tutorial.experiments reproduce --profile book``), the chapters
in two kernels at once into the notebook cache (``scripts/execute_chapters.py``), then ``jupyter-book build``
(which renders them), with an empty notebook cache (``--path-output OUT``) and an
empty experiment cache (``I2F_CACHE_DIR=OUT/i2f-cache``), so nothing is reused from earlier builds;
the summed resident memory of the build's process tree (jupyter-book, the kernels, the experiment
workers) is sampled every 0.5 s. ``--report OUT`` prints the tables of a build already made:

* per chapter: the execution time the notebook cache recorded (``OUT/_build/.jupyter_cache``);
* per experiment folder of that build (``OUT/i2f-cache/<experiment>/<profile>-<key>``): its wall time
  and the core-seconds of its phases, summed over settings, estimators and joints: the
  hyperparameter fits, the posteriors, the predictions (components, solves, torques) and the
  experiment-specific phases (``phases_s``); seed studies count once (each seed is its own folder);
* the sum of all core-seconds and that sum over the cores: the build's floor at perfect
  parallelism with today's algorithms.

``--floor`` needs no build: it fits one joint GP of each paper estimator at N = 10,000 on one
thread (the paper profile's knobs, 4-DoF PANDA; the UR10 for the data-efficiency knobs) and
multiplies the measured hyperparameter and posterior seconds by the joint fits that the paper's
two experiments and their five-seed studies make (the posterior scaled by (N / 10,000)³, the
Cholesky's order): a lower bound on their part of a cold build, before the other chapters.

Usage::

    python benchmarks/bench_book.py --cold /tmp/cold-book          # make book's profile (book; I2F_PROFILE=paper: paper)
    python benchmarks/bench_book.py --cold /tmp/cold-smoke --smoke --profile smoke   # the tool at smoke sizes
    python benchmarks/bench_book.py --report /tmp/cold-book        # the tables of that build
    python benchmarks/bench_book.py --floor                        # a few minutes: the two experiments' floor
    python benchmarks/bench_book.py --report _build --cache ~/.cache/i2f-tutorial --profile paper   # make book's own

A ``--report`` of the default caches mixes every build the caches have seen (stale folders count);
only a ``--cold`` build's folder gives one build's figures.
"""
from __future__ import annotations

import argparse
import json
import os
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover - not on Linux
        return "?"


def _tree_rss(root_pid: int) -> int:
    """Summed VmRSS (bytes) of ``root_pid`` and all its descendants, from /proc."""
    pids, total = [root_pid], 0
    while pids:
        pid = pids.pop()
        try:
            with open(f"/proc/{pid}/status") as f:
                total += next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) * 1024
            for task in os.listdir(f"/proc/{pid}/task"):
                with open(f"/proc/{pid}/task/{task}/children") as f:
                    pids.extend(int(c) for c in f.read().split())
        except (OSError, StopIteration, ValueError):
            continue
    return total


def chapter_times(build: Path) -> list[tuple[str, float]]:
    """``(notebook, execution seconds)`` per chapter, from the notebook cache of a build folder."""
    db = build / "_build" / ".jupyter_cache" / "global.db"
    if not db.exists():
        db = build / ".jupyter_cache" / "global.db"
    if not db.exists():
        raise FileNotFoundError(f"no notebook cache under {build} (looked for _build/.jupyter_cache/global.db)")
    with sqlite3.connect(db) as con:
        rows = con.execute("select uri, data from nbcache").fetchall()
    out = [(Path(uri).stem, json.loads(data or "{}").get("execution_seconds", float("nan"))) for uri, data in rows]
    return sorted(out)


#: Timing dicts of named sub-phases and the prefix their entries are summed under.
_PHASE_DICTS = {"phases_s": "phase", "predict_phases_s": "predict"}


def _walk(tree: object, sums: dict[str, float]) -> None:
    """Add every ``*_s`` number (or list of numbers) of a timing tree to ``sums`` by leaf name (wall times aside),
    and the entries of its phase dicts as ``phase:<name>`` / ``predict:<name>``."""
    if not isinstance(tree, dict):
        return
    for k, v in tree.items():
        if k == "wall_s":
            continue
        if k in _PHASE_DICTS and isinstance(v, dict):
            for name, x in v.items():
                if isinstance(x, (int, float)):
                    key = f"{_PHASE_DICTS[k]}:{name}"
                    sums[key] = sums.get(key, 0.0) + float(x)
        elif k.endswith("_s") and isinstance(v, (int, float)):
            sums[k[:-2]] = sums.get(k[:-2], 0.0) + float(v)
        elif k.endswith("_s") and isinstance(v, list) and all(isinstance(x, (int, float)) for x in v):
            sums[k[:-2]] = sums.get(k[:-2], 0.0) + float(sum(v))
        else:
            _walk(v, sums)


def experiment_times(cache: Path, profile: str | None) -> list[dict]:
    """Per experiment folder of a cache: its wall time and phase core-seconds (see the module docstring)."""
    out = []
    for res in sorted(cache.glob("*/*/results.json")):
        folder = res.parent
        if profile is not None and not folder.name.startswith(f"{profile}-"):
            continue
        r = json.loads(res.read_text())
        if "per_seed" in r:  # a seed study's combination: its seeds are folders of their own
            continue
        timing = r.get("timing", {})
        walls = [t.get("wall_s", 0.0) for t in timing.values() if isinstance(t, dict)]
        sums: dict[str, float] = {}
        _walk(timing, sums)
        out.append({"experiment": r.get("experiment", folder.parent.name), "folder": folder.name,
                    "estimators": r.get("config", {}).get("estimators"), "settings": list(timing),
                    "settings_wall_s": float(sum(walls)), "wall_s_total": r.get("wall_s_total"), "phases": sums})
    return out


def report(build: Path, cache: Path, profile: str | None, cores: int) -> dict:
    """Print the chapter and experiment tables of one build; return them."""
    chapters = chapter_times(build)
    print(f"== chapters (execution seconds from {build}/_build/.jupyter_cache)")
    for nb, s in chapters:
        print(f"  {nb:<34} {s:8.0f} s  ({s / 60:5.1f} min)")
    total = sum(s for _, s in chapters)
    print(f"  {'all chapters':<34} {total:8.0f} s  ({total / 60:5.1f} min)")
    exps = experiment_times(cache, profile)
    print(f"\n== experiment folders in {cache} (profile {profile or 'any'}): settings' wall time and core-seconds by phase")
    grand: dict[str, float] = {}
    for e in exps:
        ph = e["phases"]
        main = {k: v for k, v in sorted(ph.items(), key=lambda kv: -kv[1]) if v >= 1.0}
        print(f"  {e['experiment']:<16} {e['folder']:<22} settings {e['settings']}, estimators {e['estimators']}: "
              f"wall {e['settings_wall_s']:.0f} s")
        if main:
            print("      " + ", ".join(f"{k} {v:.0f}" for k, v in main.items()))
        for k, v in ph.items():
            grand[k] = grand.get(k, 0.0) + v
    fits = sum(v for k, v in grand.items() if k in ("hyperparameters", "posterior"))
    allcs = sum(v for k, v in grand.items() if k in ("hyperparameters", "posterior", "predict")
                or k.startswith("phase:"))
    print(f"\n== all experiments: hyperparameters {grand.get('hyperparameters', 0):.0f} core-s, posteriors "
          f"{grand.get('posterior', 0):.0f} core-s, predictions {grand.get('predict', 0):.0f} core-s; fits alone over "
          f"{cores} cores: {fits / cores / 60:.1f} min; all timed phases over {cores} cores: {allcs / cores / 60:.1f} min")
    return {"chapters": dict(chapters), "chapters_total_s": total, "experiments": exps, "phases_total_s": grand}


def _run_sampled(cmd: list[str], env: dict, log, timeout_s: float) -> tuple[float, int, int]:
    """Run ``cmd``, sampling the summed memory of its process tree every 0.5 s: ``(wall s, exit, peak bytes)``."""
    peak, stop = [0], threading.Event()
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)

    def sample() -> None:
        while not stop.wait(0.5):
            peak[0] = max(peak[0], _tree_rss(proc.pid))

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    try:
        rc = proc.wait(timeout=max(1.0, timeout_s))
    except subprocess.TimeoutExpired:
        proc.kill()
        rc = -9
    stop.set()
    th.join()
    return time.perf_counter() - t0, rc, peak[0]


def cold(out: Path, timeout_s: float, smoke: bool = False) -> dict:
    """Run the cold build into ``out`` (empty caches; ``smoke``: at the smoke sizes, to try the tool out) as
    ``make book`` does: every experiment run of the chapters in one pool (``python -m i2f_tutorial.experiments
    reproduce``), the chapters in two kernels at once (``scripts/execute_chapters.py``), then ``jupyter-book build``;
    return wall times, exit status and peak memory."""
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"--cold needs an empty or new folder (a cold build), {out} has files")
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "I2F_CACHE_DIR": str(out / "i2f-cache"), "OMP_WAIT_POLICY": "PASSIVE"}
    env.pop("I2F_SMOKE", None)
    if smoke:
        env["I2F_SMOKE"] = "1"
    profile = "smoke" if smoke else (env.get("I2F_PROFILE", "").strip().lower() or "book")
    exe = Path(sys.executable).parent / "jupyter-book"
    steps = [("experiments", [sys.executable, "-m", "i2f_tutorial.experiments", "reproduce", "--profile", profile,
                              "--no-progress"]),
             ("chapters", [sys.executable, str(ROOT / "scripts/execute_chapters.py"), "--jobs", "2", "--path-output",
                           str(out)]),
             ("sphinx", [str(exe), "build", str(ROOT), "--config", str(ROOT / "book/_config.yml"), "--toc",
                           str(ROOT / "book/_toc.yml"), "--builder", "html", "--keep-going", "--path-output", str(out)])]
    result = {"wall_s": 0.0, "exit": 0, "peak_rss_gib": 0.0, "steps": {}}
    with open(out / "build.log", "w") as log:
        for name, cmd in steps:
            print(f"$ {' '.join(cmd)}\n  (I2F_CACHE_DIR={env['I2F_CACHE_DIR']}; load average {_load()})", flush=True)
            log.write(f"$ {' '.join(cmd)}\n")
            log.flush()
            wall, rc, peak = _run_sampled(cmd, env, log, timeout_s - result["wall_s"])
            print(f"  {name}: {wall:.0f} s, exit {rc}, peak {peak / 2**30:.2f} GiB", flush=True)
            result["steps"][name] = {"wall_s": wall, "exit": rc, "peak_rss_gib": peak / 2**30}
            result["wall_s"] += wall
            result["peak_rss_gib"] = max(result["peak_rss_gib"], peak / 2**30)
            if rc != 0:
                result["exit"] = rc
                break
    wall = result["wall_s"]
    print(f"cold build: {wall:.0f} s ({wall / 60:.1f} min), exit {result['exit']}, peak memory of the process tree "
          f"{result['peak_rss_gib']:.2f} GiB (sampled every 0.5 s); load average after {_load()}; log {out / 'build.log'}")
    return result


def _unit_costs(name: str, dof: int | None, knobs: dict, estimators: tuple[str, ...]) -> dict[str, tuple[float, float]]:
    """Measured ``(hyperparameter s, posterior s)`` of one joint GP per estimator at N = 10,000, one thread."""
    import torch

    from i2f_tutorial import data, robots
    from i2f_tutorial.estimators import get_estimator

    torch.set_num_threads(1)
    robot = robots.load(name, dof=dof) if dof else robots.load(name)
    train = data.simulate(robot, 100.0, seed=1)
    out = {}
    for e in estimators:
        model = get_estimator(e).make(robot, progress=False, **knobs)
        xs, y = model.training_inputs(train)
        j = robot.dof // 2  # a middle joint: the first and last are the cheapest and dearest to fit
        _, _, (hyp, post) = model.fit_joint(j, xs[j], y[:, j])
        out[e] = (hyp, post)
        print(f"  {name}{'' if dof is None else dof} {e:>6}: hyperparameters {out[e][0]:5.1f} s, posterior "
              f"{out[e][1]:5.1f} s (one joint, N = {len(train.q):,}, one thread)", flush=True)
    return out


def floor(cores: int) -> dict:
    """The two paper experiments' and their seed studies' fit core-seconds, from measured unit costs."""
    from i2f_tutorial.experiments import get_profile

    prof = get_profile("paper")
    total, lines = 0.0, []
    for exp, robot, dof, n_joints in (("dof_sweep", "panda", 4, None), ("data_efficiency", "ur10", None, 6)):
        cfg = prof.experiment(exp)
        unit = _unit_costs(robot, dof, dict(cfg.inverse), cfg.estimators)
        study = prof.seed_study(exp)
        runs = [(s, 1) for s in cfg.settings] + [(s, len(study.seeds) - 1) for s in study.settings]
        core_s = 0.0
        for s, times in runs:
            joints = s if exp == "dof_sweep" else n_joints
            N = cfg.train_duration * cfg.rate if exp == "dof_sweep" else s * cfg.rate
            core_s += times * joints * sum(h + p * (N / 1e4) ** 3 for h, p in unit.values())
        lines.append((exp, core_s))
        total += core_s
    for exp, cs in lines:
        print(f"  {exp:<16} with its seed study: {cs:6.0f} core-s of joint fits ({cs / cores / 60:.1f} min on {cores} cores)")
    print(f"  both: {total:.0f} core-s, at least {total / cores / 60:.1f} min of a cold build on {cores} cores "
          "(fits only: no predictions, figures, other chapters or Sphinx)")
    return {"core_s": dict(lines), "floor_min": total / cores / 60}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    group = ap.add_mutually_exclusive_group(required=True)
    group.add_argument("--cold", metavar="OUT", help="run a cold build into OUT (new or empty folder), then report")
    group.add_argument("--report", metavar="BUILD", help="report a finished build folder (its --path-output)")
    group.add_argument("--floor", action="store_true", help="the paper experiments' fit floor from measured unit costs")
    ap.add_argument("--cache", help="experiment cache of that build (default: BUILD/i2f-cache)")
    ap.add_argument("--profile", default=None,
                    help="only experiment folders of this profile (default: every folder; a book build fills paper-* "
                         "folders for the paper's two experiments and book-* folders for the rest)")
    ap.add_argument("--cores", type=int, default=os.cpu_count() or 1, help="cores of the floor estimate")
    ap.add_argument("--smoke", action="store_true", help="--cold at the smoke sizes (minutes; to try the tool)")
    ap.add_argument("--timeout", type=float, default=6 * 3600, help="kill a cold build after this many seconds")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    result = {"command": " ".join(["python", "benchmarks/bench_book.py"] + list(sys.argv[1:] if argv is None else argv))}
    if args.floor:
        print(f"$ {result['command']}  (load average {_load()})")
        result["floor"] = floor(args.cores)
        print(f"load average after: {_load()}")
        if args.json:
            Path(args.json).write_text(json.dumps(result, indent=1))
        return 0
    build = Path(args.cold or args.report).expanduser()
    if args.cold:
        result["cold"] = cold(build, args.timeout, smoke=args.smoke)
    cache = Path(args.cache).expanduser() if args.cache else build / "i2f-cache"
    result.update(report(build, cache, args.profile, args.cores))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    return 0 if result.get("cold", {}).get("exit", 0) == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
