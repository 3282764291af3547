"""What every figure of the experiments shares: the figure to draw on, and each estimator's colour and label.

Colours and labels come from the estimator registry (:mod:`i2f_tutorial.estimators`), so an
estimator looks the same in every figure, in the chapters and in the animations.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Sequence

from ..estimators import ESTIMATORS

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["figure_of", "color_of", "label_of", "run_estimators", "patch"]


def figure_of(fig: "Figure | None", **kw: Any) -> "Figure":
    """``fig``, or a new pyplot figure made with ``kw``."""
    if fig is not None:
        return fig
    import matplotlib.pyplot as plt

    return plt.figure(**kw)


def color_of(name: str) -> str:
    """The registered estimator's colour (``"C0"`` for an unknown name)."""
    return ESTIMATORS[name].color if name in ESTIMATORS else "C0"


def label_of(name: str) -> str:
    """The registered estimator's math label (the name itself for an unknown one)."""
    return ESTIMATORS[name].math_label if name in ESTIMATORS else name


def run_estimators(results: dict | None, available: Sequence[str]) -> list[str]:
    """The run's estimators (``results["config"]["estimators"]``), else the registered ones in ``available``."""
    names = (results or {}).get("config", {}).get("estimators")
    if names:
        return list(names)
    return [e for e in ESTIMATORS if e in available] or list(available)


def patch(color: str, label: str) -> Any:
    """A legend patch of ``color``."""
    from matplotlib.patches import Patch

    return Patch(facecolor=color, alpha=0.7, label=label)
