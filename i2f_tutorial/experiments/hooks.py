"""The hooks of an experiment that the runner and the executors call: :class:`ExperimentHooks`.

A :class:`typing.Protocol` of :class:`~i2f_tutorial.experiments.Experiment`, so that the runner
(:mod:`~i2f_tutorial.experiments.runner`), the records and the executors name what they call on an
experiment without importing the experiments' base class (which imports the runner).
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Protocol

import numpy as np

from .profiles import ExperimentConfig

if TYPE_CHECKING:
    from ..data import Dataset
    from ..robots import Robot

__all__ = ["ExperimentHooks"]


class ExperimentHooks(Protocol):
    """What the runner and the executors call on an experiment (:class:`~i2f_tutorial.experiments.Experiment`)."""

    name: str
    setting_type: Callable[[str], Any]
    fits_models: bool
    results_version: int

    def normalize(self, setting: Any) -> Any:
        """The canonical value of a setting."""

    def label(self, setting: Any) -> str:
        """File label of a setting."""

    def validate(self, cfg: ExperimentConfig) -> None:
        """Check a configuration."""

    def before_run(self, cfg: ExperimentConfig, request: Any) -> None:
        """Work before the run (a derived experiment runs its sources)."""

    def cache_config(self, cfg: ExperimentConfig, device: str, *, threads: int | None = None) -> dict:
        """The cache key's content."""

    def cost(self, cfg: ExperimentConfig, setting: Any) -> float:
        """Relative cost of a setting."""

    def model_settings(self, cfg: ExperimentConfig) -> tuple:
        """The settings whose models are saved."""

    def robot(self, cfg: ExperimentConfig, setting: Any = None) -> "Robot":
        """The robot of a setting."""

    def datasets(self, cfg: ExperimentConfig, robot: "Robot", setting: Any = None,
                 context: Any = None) -> tuple["Dataset", "Dataset"]:
        """The data of a setting."""

    def prepare(self, cfg: ExperimentConfig) -> Any:
        """Context shared by the settings."""

    def compute(self, cfg: ExperimentConfig, setting: Any, context: Any, *, device: str = "cpu",
                progress: bool = False, status: Callable[[str], Any] | None = None,
                model_dir: Path | None = None) -> tuple[dict, dict[str, np.ndarray]]:
        """Numbers and arrays of one setting."""

    def assemble(self, cfg: ExperimentConfig, per: dict) -> dict:
        """``results.json`` from the per-setting numbers."""

    def plot(self, results: dict, errors: dict[str, np.ndarray]) -> dict:
        """Figures of a run."""

    def plot_seeds(self, results: dict) -> dict:
        """Figures of a run over seeds."""
