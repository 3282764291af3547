"""Page helpers for the chapters: tables, errors, embedded animations, rollouts.

What several chapters repeat lives here, so each chapter shows only its own idea:

* :func:`md_table`, :func:`show_table`: a Markdown table from rows of formatted cells;
* :func:`profile_note`: which profile a page's numbers come from, and how to get the others;
* :func:`rmse`: root-mean-square error;
* :func:`embed`, :func:`save_html`, :func:`size_mb`: a self-contained animation page from
  :func:`i2f_tutorial.animation.animate` shown inline, written to a file, or measured;
* :func:`show_rollouts`: the open-loop simulation block of chapters 4 and 5 (distances to
  the true robot at checkpoints, the figure, the meshcat animation with ghosts).
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

if TYPE_CHECKING:
    from IPython.display import HTML

    from .robots import Robot
    from .rollout import Rollout

__all__ = ["md_table", "show_table", "profile_note", "rmse", "embed", "save_html", "size_mb", "show_rollouts", "CHECKPOINTS"]

#: Times (s) at which :func:`show_rollouts` prints the distance to the reference (those
#: inside the horizon), before the last sample.
CHECKPOINTS: tuple[float, ...] = (0.1, 0.25, 0.5, 1.0, 2.0, 3.0, 5.0)


# --------------------------------------------------------------------------- tables
def _cell(c: Any) -> str:
    return str(c).replace("|", "\\|")  # a literal | would split the cell


def md_table(header: Sequence[Any], rows: Sequence[Sequence[Any]]) -> str:
    """A Markdown (GitHub pipe) table from a header and rows of already formatted cells.

    Cells are converted with ``str`` and ``|`` is escaped as ``\\|``, so a cell such as
    ``"|ĝ - g|"`` stays one cell.

    Args:
        header: the column titles, ``m`` of them.
        rows: the rows, each of ``m`` cells (strings, or anything ``str`` formats).
    Returns:
        The table, ``len(rows) + 2`` lines joined by ``"\\n"`` (header, ``|---|...`` rule, rows).
    Raises:
        ValueError: an empty header, or a row whose length differs from the header's.
    """
    header = list(header)
    if not header:
        raise ValueError("header must name at least one column")
    lines = ["| " + " | ".join(_cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    for i, row in enumerate(rows):
        row = list(row)
        if len(row) != len(header):
            raise ValueError(f"row {i} has {len(row)} cells, the header {len(header)}: {row!r}")
        lines.append("| " + " | ".join(_cell(c) for c in row) + " |")
    return "\n".join(lines)


def show_table(header: Sequence[Any], rows: Sequence[Sequence[Any]]) -> None:
    """Display :func:`md_table` ``(header, rows)`` as rendered Markdown (in a notebook and the book)."""
    from IPython.display import Markdown, display

    display(Markdown(md_table(header, rows)))


_PROFILE_WORDS = {
    "paper": "the **paper** profile (the paper's sizes and statistics)",
    "book": "the **book** profile (each study at the smallest size that resolves its claim, so that a first "
            "`make book` computes every chapter on a reader's machine)",
    "smoke": "the **smoke** profile (toy sizes for the tests: the numbers only show that the code runs)",
}


def profile_note(*runs: Any) -> str:
    """A Markdown line saying which profile the numbers of ``runs`` come from.

    Args:
        runs: :class:`~i2f_tutorial.experiments.ExperimentRun` objects (their ``profile`` is the one their
            configuration belongs to: ``"paper"`` for the paper's two experiments in a book build).
    Returns:
        One sentence per distinct profile, and, unless every run is the paper's, how to compute and
        render the paper profile (``make reproduce``, then ``I2F_PROFILE=paper make book``).
    Raises:
        ValueError: no runs.
    """
    if not runs:
        raise ValueError("profile_note needs at least one experiment run")
    by: dict[str, list[str]] = {}
    for r in runs:
        by.setdefault(str(r.profile), []).append(f"`{r.experiment}`")
    parts = [f"{', '.join(dict.fromkeys(names))}: {_PROFILE_WORDS.get(p, f'the **{p}** profile')}"
             for p, names in by.items()]
    text = "Numbers on this page come from " + "; ".join(parts) + "."
    if set(by) != {"paper"}:
        text += (" `make reproduce` computes every experiment at the paper's sizes and "
                 "`I2F_PROFILE=paper make book` renders this page from them.")
    return text


def rmse(a: np.ndarray, b: np.ndarray, axis: int | tuple[int, ...] | None = 0) -> np.ndarray | float:
    """Root-mean-square error ``sqrt(mean((a - b)²))``, e.g. per joint over time.

    Args:
        a, b: arrays of the same (or broadcastable) shape, e.g. ``(T, n)`` torques in N·m.
        axis: axis the mean runs over: 0 (default) gives one value per joint, shape ``(n,)``;
            ``None`` pools every entry into one number.
    Returns:
        The RMSE in the units of ``a``: an array without ``axis``, or a float for ``axis=None``.
    """
    out = np.sqrt(np.mean((np.asarray(a, dtype=float) - np.asarray(b, dtype=float)) ** 2, axis=axis))
    return float(out) if np.ndim(out) == 0 else out


# --------------------------------------------------------------------------- animation pages
def _srcdoc_escape(html: str) -> str:
    # inside a double-quoted attribute only & and " need escaping
    return html.replace("&", "&amp;").replace('"', "&quot;")


def embed(html: str, height: int = 400) -> HTML:
    """Show an animation page inline, in a notebook and in the built static book.

    The page goes into an ``<iframe srcdoc="...">`` (escaped), so it carries everything
    it needs and plays without a server or internet access.

    Args:
        html: a page from :func:`i2f_tutorial.animation.animate` (or any self-contained HTML).
        height: iframe height in pixels.
    Returns:
        An ``IPython.display.HTML`` object (display it, or leave it last in a cell).
    Raises:
        ValueError: ``html`` is not an HTML page, or ``height`` is not a positive integer.
    """
    from IPython.display import HTML

    if not isinstance(html, str) or "<html" not in html.lower():
        raise ValueError("html must be an HTML page (str) such as the one animate() returns")
    if not (isinstance(height, (int, np.integer)) and height > 0):
        raise ValueError(f"height must be a positive number of pixels, got {height!r}")
    return HTML(
        f'<div class="i2f-animation"><iframe srcdoc="{_srcdoc_escape(html)}" '
        f'style="width: 100%; height: {int(height)}px; border: none" loading="lazy"></iframe></div>'
    )


def save_html(html: str, path: str | Path) -> Path:
    """Write an animation page to ``path`` (UTF-8, parent folders created); it opens from ``file://``.

    Returns:
        The path written, as a :class:`~pathlib.Path`.
    """
    if not isinstance(html, str):
        raise TypeError(f"html must be a str, got {type(html).__name__}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(html, encoding="utf-8")
    return path


def size_mb(html: str) -> float:
    """Size of an HTML page in MB (10⁶ bytes, UTF-8), e.g. to state it under a figure."""
    if not isinstance(html, str):
        raise TypeError(f"html must be a str, got {type(html).__name__}")
    return len(html.encode("utf-8")) / 1e6


# --------------------------------------------------------------------------- rollouts
def show_rollouts(
    robot: Robot,
    rollouts: Mapping[str, Rollout],
    *,
    reference: str = "true robot",
    colors: Mapping[str, Any] | None = None,
    fps: float = 15,
    mesh: str = "collision",
    height: int = 450,
    checkpoints: Sequence[float] = CHECKPOINTS,
    figsize: tuple[float, float] | None = None,
    joints: Sequence[int] | None = None,
) -> HTML:
    """Print, plot and animate open-loop rollouts of learned models against a reference.

    The block of chapters 4 and 5, for rollouts from :func:`i2f_tutorial.rollout.simulate_models`
    (same initial state, same torques). With ``T`` samples at ``rate`` Hz (horizon
    ``T / rate`` s), it

    1. prints, for each rollout other than ``reference``, one line
       ``"<label>: distance to the <reference>'s joint positions (rad) at 0.1 s: 0.00123, ..."``
       with :func:`~i2f_tutorial.rollout.divergence` at each checkpoint below the horizon and
       at the last sample ``(T - 1) / rate`` (non-finite distances are skipped), followed, if
       its integration stopped, by ``"; integration stopped at t = 0.42 s (speed beyond the
       bound of rollout.integrate)"`` (a rollout that stopped before the first checkpoint gets
       ``"<label>: integration stopped at t = ... s (...), before the first checkpoint"``);
    2. draws :func:`i2f_tutorial.plots.plot_rollouts` in a figure of ``figsize`` and calls
       ``plt.show()``;
    3. records :func:`i2f_tutorial.animation.animate`: the reference robot solid (``mesh``
       meshes), every other rollout a ghost (collision meshes, NaN tail held by
       :func:`~i2f_tutorial.rollout.hold_last_finite`) in its plot colour, and prints
       ``"<T / rate> s at about <fps> fps, <mesh> meshes for the <reference>: <size> MB"``;
    4. returns the page as :func:`embed` ``(html, height)``: leave the call last in a cell.

    Args:
        robot: the :class:`~i2f_tutorial.robots.Robot` the rollouts move (the reference's model).
        rollouts: label -> :class:`~i2f_tutorial.rollout.Rollout`, all with the same ``t``
            (``T >= 2`` samples) and ``q`` of shape ``(T, robot.dof)`` in rad, e.g.
            ``{"true robot": ..., "GIP (I2F)": ..., "SE_FD": ...}``.
        reference: label of the rollout the others are compared with.
        colors: label -> matplotlib colour overriding the defaults of
            :func:`~i2f_tutorial.plots.plot_rollouts` (reference black, estimator labels such
            as ``"GIP (I2F)"`` in their registry colour, others C1, C2, ...); ghosts get the same.
        fps: animation frame rate in (0, 60] Hz.
        mesh: ``"collision"`` (~1.2 MB page for the PANDA) or ``"visual"`` (~15 MB) for the
            reference robot.
        height: iframe height in pixels.
        checkpoints: times in s at which to print the distances (those below the horizon).
        figsize: figure size in inches (default ``(8, 1.5 * (joints + 1) + 0.6)``).
        joints: joint indices to plot (0-based; default all).
    Returns:
        The ``IPython.display.HTML`` object of :func:`embed`.
    Raises:
        ValueError: no rollouts, ``reference`` missing, fewer than 2 samples or differing
            lengths, or a bad argument of :func:`~i2f_tutorial.animation.animate`.
    """
    import matplotlib.pyplot as plt

    from . import animation, plots
    from .rollout import divergence, hold_last_finite

    if not isinstance(rollouts, Mapping) or not rollouts:
        raise ValueError("rollouts must be a non-empty mapping label -> Rollout")
    if reference not in rollouts:
        raise ValueError(f"reference {reference!r} is not among the rollouts {list(rollouts)}")
    ref = rollouts[reference]
    T = len(ref.t)
    if T < 2 or any(len(ro.t) != T for ro in rollouts.values()):
        raise ValueError(f"rollouts must share one time grid of at least 2 samples; lengths "
                         f"{ {k: len(ro.t) for k, ro in rollouts.items()} }")
    rate = ref.rate
    seconds = T / rate
    # checkpoints inside the horizon (c < T / rate, robust to the round-off of rate), then the last sample
    at = [(c, min(int(round(c * rate)), T - 1)) for c in checkpoints if c * rate < T - 1e-6]
    at.append(((T - 1) / rate, T - 1))
    for label, ro in rollouts.items():
        if label == reference:
            continue
        d = divergence(ref.q, ro.q)
        errs = ", ".join(f"{c:g} s: {d[k]:.3g}" for c, k in at if np.isfinite(d[k]))
        stop = "" if ro.diverged_at is None else (f"integration stopped at t = {ro.t[ro.diverged_at]:.2f} s "
                                                  "(speed beyond the bound of rollout.integrate)")
        if errs:
            print(f"{label}: distance to the {reference}'s joint positions (rad) at {errs}" + (stop and f"; {stop}"))
        else:  # stopped before the first checkpoint
            print(f"{label}: {stop}, before the first checkpoint")

    n_plot = ref.q.shape[1] if joints is None else len(joints)
    figsize = (8.0, 1.5 * (n_plot + 1) + 0.6) if figsize is None else figsize
    fig = plots.plot_rollouts(rollouts, reference=reference, joints=joints, colors=colors,
                              fig=plt.figure(figsize=figsize))
    colors = {ln.get_label(): ln.get_color() for ln in fig.axes[0].lines}  # what the figure drew
    plt.show()

    ghosts = {label: hold_last_finite(ro.q) for label, ro in rollouts.items() if label != reference}
    html = animation.animate(robot, ref.q, rate, ghosts=ghosts, fps=fps, mesh=mesh,
                             ghost_colors=[colors[label] for label in ghosts])
    print(f"{seconds:g} s at about {fps:g} fps, {mesh} meshes for the {reference}: {size_mb(html):.1f} MB")
    return embed(html, height=height)
