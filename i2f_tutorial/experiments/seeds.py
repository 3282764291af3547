"""Statistics over seeds: an experiment repeated on independent training and test trajectories.

The paper reports one draw of data. With ``ExperimentConfig.seeds`` (``experiments.run(...,
seeds=range(5))``, CLI ``--seeds 0 1 2 3 4``) the runner repeats the experiment once per seed
(:func:`seed_config`: seed 0 is the configuration itself, so its cache is the single run's; seed
``s`` shifts both trajectory seeds by ``100 s`` and the models' subset seed by ``s``). Each seed is
an ordinary cached run (resumable, parallel over its settings); :func:`combine_seeds` then
gathers every seed's numbers and their mean, standard deviation and 95 % interval of the mean
(Student's t), leaf by leaf of ``results.json``. :func:`paired_comparison` tests a claim ("A's
error is below B's") across seeds, pairing the two on the same data.

``results.json`` of a seeds run::

    {"seeds": [0, 1, ...], "per_seed": {"0": <that seed's results.json, without bookkeeping>, ...},
     "over_seeds": {"n": k, "mean": <tree>, "std": <tree>, "ci95_low": <tree>, "ci95_high": <tree>},
     "experiment", "profile", "key", "config", "version", "wall_s_total", "integrity"}

where ``<tree>`` has the per-seed results' structure, with each number (and each list of numbers)
replaced by its statistic over the seeds (None where a seed has None there).
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from .profiles import ExperimentConfig, check_seeds

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["seed_config", "combine_seeds", "seed_values", "seed_table", "paired_comparison", "PairedComparison",
           "check_seeds", "t95", "plot_seeds", "SEED_STRIDE", "BOOKKEEPING"]

#: Trajectory seeds of seed ``s`` are the configuration's plus ``SEED_STRIDE * s``.
SEED_STRIDE = 100
#: Keys of ``results.json`` that describe the run rather than its results (left out of ``per_seed``).
BOOKKEEPING = ("experiment", "profile", "key", "config", "version", "wall_s_this_call", "integrity")


def seed_config(cfg: ExperimentConfig, seed: int) -> ExperimentConfig:
    """The single-run configuration of ``seed``: 0 is ``cfg`` itself; ``s`` moves the data and subset seeds.

    Seed ``s`` draws independent training and test trajectories (``train_seed`` and
    ``test_seed`` plus ``SEED_STRIDE * s``) and another hyperparameter subset (the models'
    ``seed`` knob plus ``s``, in ``inverse``, ``forward`` and every ``estimator_knobs`` entry that
    sets its own ``seed``); everything else is ``cfg``'s.

    Raises:
        ValueError: an estimator whose own knobs (:attr:`Estimator.knobs
            <i2f_tutorial.estimators.Estimator.knobs>`, which win over the configuration's) fix ``seed``:
            its subset would not vary across seeds.
    """
    (seed,) = check_seeds([seed])
    base = cfg.replace(seeds=())
    if seed == 0:
        return base
    from ..estimators import get_estimator
    from ..models import TrainingConfig

    frozen = [n for n in cfg.estimators if "seed" in get_estimator(n).knobs]
    if frozen:
        raise ValueError(f"estimators {frozen} fix the 'seed' knob in their own knobs, which win over the "
                         "configuration's: their hyperparameter subset would be the same for every seed of the study; "
                         "register them without 'seed' (set it in estimator_knobs, which the seeds shift)")
    default = TrainingConfig().seed
    knobs = {k: {**getattr(cfg, k), "seed": getattr(cfg, k).get("seed", default) + seed} for k in ("inverse", "forward")}
    own = {e: ({**k, "seed": k["seed"] + seed} if "seed" in k else k) for e, k in cfg.estimator_knobs.items()}
    return base.replace(train_seed=cfg.train_seed + SEED_STRIDE * seed, test_seed=cfg.test_seed + SEED_STRIDE * seed,
                        estimator_knobs=own, **knobs)


def t95(k: int) -> float:
    """The 97.5 % quantile of Student's t with ``k - 1`` degrees of freedom (a 95 % interval of a mean of ``k``)."""
    from scipy.stats import t

    return float(t.ppf(0.975, k - 1))


def _is_number(x: Any) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def _stat(values: list, kind: str) -> Any:
    """One statistic over the seeds of one leaf (a number, a list of numbers, a dict of them)."""
    first = values[0]
    if isinstance(first, dict):
        keys = [k for k in first if all(isinstance(v, dict) and k in v for v in values)]
        return {k: _stat([v[k] for v in values], kind) for k in keys}
    if isinstance(first, list):
        if all(isinstance(v, list) and len(v) == len(first) for v in values):
            return [_stat([v[i] for v in values], kind) for i in range(len(first))]
        return None
    if not all(_is_number(v) and math.isfinite(v) for v in values):
        return None
    a = np.asarray(values, dtype=float)
    k = len(a)
    if kind == "mean":
        return float(a.mean())
    sd = float(a.std(ddof=1)) if k > 1 else 0.0
    if kind == "std":
        return sd
    half = t95(k) * sd / math.sqrt(k) if k > 1 else 0.0
    return float(a.mean() - half) if kind == "ci95_low" else float(a.mean() + half)


def combine_seeds(per_seed: dict) -> dict:
    """Every seed's results and, leaf by leaf, their mean, std and 95 % interval of the mean.

    Args:
        per_seed: seed -> that seed's ``results.json`` content (bookkeeping keys are dropped).
    Returns:
        ``{"seeds", "per_seed", "over_seeds"}`` (see this module's docstring).
    Raises:
        ValueError: no seeds.
    """
    if not per_seed:
        raise ValueError("combine_seeds needs the results of at least one seed")
    seeds = sorted(per_seed)
    clean = {str(s): {k: v for k, v in per_seed[s].items() if k not in BOOKKEEPING} for s in seeds}
    trees = [clean[str(s)] for s in seeds]
    over = {"n": len(seeds)}
    for kind in ("mean", "std", "ci95_low", "ci95_high"):
        over[kind] = _stat(trees, kind)
    return {"seeds": list(seeds), "per_seed": clean, "over_seeds": over}


@dataclass(frozen=True)
class PairedComparison:
    """A paired comparison of two estimators' errors across seeds (see :func:`paired_comparison`).

    Attributes:
        n: seeds compared. wins: seeds in which ``a < b``.
        ratio: geometric mean over seeds of ``a / b``.
        ratio_ci95: 95 % interval of that ratio (Student's t on the log ratios).
        p_value: two-sided p-value of the paired t-test on the log ratios (1.0 for one seed).
    """

    n: int
    wins: int
    ratio: float
    ratio_ci95: tuple[float, float]
    p_value: float

    @property
    def a_below_b(self) -> bool:
        """Whether ``a < b`` is supported: the whole 95 % interval of the ratio lies below 1."""
        return self.ratio_ci95[1] < 1.0

    @property
    def a_not_above_b(self) -> bool:
        """Whether ``a <= b`` is supported: the 95 % interval of the ratio reaches below 1 (no evidence a > b)."""
        return self.ratio_ci95[0] <= 1.0

    def as_dict(self) -> dict:
        """JSON-friendly numbers."""
        return {"n": self.n, "wins": self.wins, "ratio": self.ratio, "ratio_ci95": list(self.ratio_ci95),
                "p_value": self.p_value}


def paired_comparison(a: Sequence[float], b: Sequence[float]) -> PairedComparison:
    """Compare positive errors ``a[k]`` and ``b[k]`` measured on the same seed ``k``.

    The log ratio ``log(a_k / b_k)`` removes what the seeds share (an easy or hard trajectory) and
    turns "how much smaller" into a symmetric quantity; its mean and 95 % interval (Student's t)
    give the geometric-mean ratio and its interval.

    Raises:
        ValueError: lengths differ, fewer than 2 seeds, or values that are not positive and finite.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"a and b must be 1-D and of the same length (one value per seed), got {a.shape} and {b.shape}")
    if len(a) < 2:
        raise ValueError(f"a paired comparison needs at least 2 seeds, got {len(a)}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.all(a > 0) and np.all(b > 0)):
        raise ValueError("paired_comparison compares positive, finite errors")
    d = np.log(a / b)
    k = len(d)
    m, sd = float(d.mean()), float(d.std(ddof=1))
    half = t95(k) * sd / math.sqrt(k)
    if sd > 0:
        from scipy.stats import t

        p = float(2 * t.sf(abs(m) / (sd / math.sqrt(k)), k - 1))
    else:
        p = 0.0 if m != 0 else 1.0
    return PairedComparison(k, int(np.sum(a < b)), math.exp(m), (math.exp(m - half), math.exp(m + half)), p)


def _leaf(tree: dict, block: str | tuple, estimator: str, setting: Any) -> Any:
    name, sub = (block, None) if isinstance(block, str) else block
    v = tree.get(name, {}).get(estimator, {}).get(str(setting))
    if v is not None and sub is not None:
        v = v.get(sub) if isinstance(v, dict) else None
    return v


def seed_values(results: dict, block: str | tuple, estimator: str, setting: Any) -> np.ndarray:
    """One number per seed: ``per_seed[s][block][estimator][setting]`` (``block`` may be
    ``(name, key)`` for a dict there, e.g. ``("acc_error_clean", "median")``).

    Returns:
        (k,) values in the order of ``results["seeds"]`` (NaN where a seed has none).
    Raises:
        ValueError: not the results of a run over seeds, or a leaf that is not a number.
    """
    if "per_seed" not in results:
        raise ValueError("seed_values needs the results of a run over seeds (no 'per_seed' block)")
    out = []
    for s in results["seeds"]:
        v = _leaf(results["per_seed"][str(s)], block, estimator, setting)
        if v is not None and not _is_number(v):
            raise ValueError(f"{block!r} of {estimator!r} at {setting!r} is not a number (got {type(v).__name__}); "
                             "name a scalar leaf, e.g. ('acc_error_clean', 'median')")
        out.append(np.nan if v is None else float(v))
    return np.asarray(out)


def seed_table(results: dict, block: str | tuple, *, fmt: str = "{:.4f}") -> str:
    """Markdown table of one scalar block over seeds: rows estimators, columns settings, cells
    ``mean [95 % interval]`` (the ``over_seeds`` statistics of :func:`combine_seeds`; "–" where a
    seed has no number) with the number of seeds in the header."""
    from ..book import md_table
    from ..estimators import labels

    seed_values(results, block, *_first_leaf(results, block))  # a scalar leaf, or a clear error
    first = results["per_seed"][str(results["seeds"][0])]
    name = block if isinstance(block, str) else block[0]
    ests = list(first.get(name, {}))
    settings = list(first[name][ests[0]]) if ests else []
    over = results["over_seeds"]
    text = labels()
    rows = []
    for e in ests:
        row = [text.get(e, e)]
        for st in settings:
            m, lo, hi = (_leaf(over[k], block, e, st) for k in ("mean", "ci95_low", "ci95_high"))
            row.append("–" if m is None else f"{fmt.format(m)} [{fmt.format(lo)}, {fmt.format(hi)}]")
        rows.append(row)
    label = block if isinstance(block, str) else "/".join(block)
    return md_table([f"{label} ({len(results['seeds'])} seeds)"] + [str(s) for s in settings], rows)


def _first_leaf(results: dict, block: str | tuple) -> tuple[str, str]:
    """(estimator, setting) of the first leaf of ``block`` in the first seed's results."""
    name = block if isinstance(block, str) else block[0]
    first = results["per_seed"][str(results["seeds"][0])][name]
    est = next(iter(first))
    return est, next(iter(first[est]))


def plot_seeds(results: dict, blocks: dict, *, setting_label: str = "{}", fig: "Figure | None" = None,
               log: bool = True) -> "Figure":
    """Every seed's value of some scalar blocks, per setting and estimator, with the mean and its 95 % interval.

    One row of panels per block, one panel per setting. In each panel every estimator has a
    column of dots (one per seed; the same seed joined by a thin grey line across estimators, so
    paired differences show) and a black bar: the mean and the 95 % interval of the mean over seeds
    (Student's t; on log axes those of the logarithms, i.e. the geometric mean, so the interval
    stays positive).

    Args:
        results: ``run.results`` of a run over seeds (:func:`~i2f_tutorial.experiments.seeds.combine_seeds`).
        blocks: block (a name, or ``(name, key)``) -> y-axis label, e.g. ``{"rmse": "torque RMSE (N·m)"}``.
        setting_label: format of a panel's title from its setting, e.g. ``"{} DoF"``.
        fig: figure to draw into (default: a new one). log: logarithmic y axes.
    Returns:
        The figure.
    Raises:
        ValueError: not the results of a run over seeds.
    """
    from ..plots.style import color_of as _color, figure_of as _figure, label_of as _label

    if "per_seed" not in results:
        raise ValueError("plot_seeds needs the results of a run over seeds (no 'per_seed' block)")
    first = results["per_seed"][str(results["seeds"][0])]
    blocks = {b: lab for b, lab in blocks.items() if (b if isinstance(b, str) else b[0]) in first}
    names = [b if isinstance(b, str) else b[0] for b in blocks]
    settings = list(next(iter(first[names[0]].values())))
    fig = _figure(fig, figsize=(3.2 * len(settings) + 1, 2.8 * len(blocks)), layout="constrained")
    axes = fig.subplots(len(blocks), len(settings), squeeze=False)
    for r, (block, ylabel) in enumerate(blocks.items()):
        name = block if isinstance(block, str) else block[0]
        ests = list(first[name])
        for c, st in enumerate(settings):
            ax = axes[r, c]
            vals = np.array([seed_values(results, block, e, st) for e in ests])  # (E, k)
            x = np.arange(len(ests))
            ax.plot(x, vals, color="0.75", lw=0.6, zorder=1)
            for i, e in enumerate(ests):
                v = vals[i][np.isfinite(vals[i])]
                ax.scatter(np.full(len(vals[i]), i), vals[i], s=14, color=_color(e), zorder=2)
                if len(v) > 1 and (not log or np.all(v > 0)):
                    w = np.log(v) if log else v
                    m, half = w.mean(), t95(len(w)) * w.std(ddof=1) / np.sqrt(len(w))
                    lo, mid, hi = (np.exp([m - half, m, m + half]) if log else np.array([m - half, m, m + half]))
                    ax.errorbar(i + 0.18, mid, yerr=[[mid - lo], [hi - mid]], fmt="_", color="k", ms=10, capsize=3,
                                zorder=3)
            ax.set_xticks(x, [_label(e) for e in ests], fontsize=8)
            ax.set_xlim(-0.5, len(ests) - 0.3)
            if log:
                ax.set_yscale("log")
            ax.set_title(setting_label.format(st), fontsize=10)
            ax.grid(True, axis="y", alpha=0.3)
        axes[r, 0].set_ylabel(ylabel, fontsize=9)
    mean = "geometric mean" if log else "mean"
    fig.suptitle(f"{len(results['seeds'])} seeds (dots), {mean} and its 95 % interval (bars)", fontsize=10)
    return fig
