"""k-nearest-neighbour regressors of the inverse and the forward dynamics: the non-parametric floor a learned model must beat.

A kNN regressor (Cover and Hart 1967; scikit-learn's :class:`sklearn.neighbors.KNeighborsRegressor`) predicts
the average of the ``k`` training targets whose inputs are nearest to the query, uniformly or weighted by the
inverse distance. Here the inputs are standardized with the **training** split's mean and standard deviation
(every input dimension then weighs the same in the Euclidean distance), and ``k`` and the weighting are chosen on
the training split only, by blocked (contiguous) K-fold cross-validation over time with a purge gap on both sides
of each validation block (:func:`blocked_folds`), so that the time neighbours of a validation sample, which a
trajectory makes near copies of it, are never among its training neighbours.

* :class:`KNNInverseModel`: ``tau = f(q, qd, qdd)`` from standardized ``(q, q̇, q̈)`` (the map of eq. 1 learned
  without any structure); an inverse-dynamics callable with ``dynamics = "inverse"``, so Inverse2Forward's
  queries of eqs. 7-9 can read ``g``, ``B`` and ``n`` off it (:func:`~i2f_tutorial.inverse2forward.forward_model`).
  A piecewise-constant regressor has ``B`` = 0 almost everywhere, so its accelerations are poor: an honest floor.
* :class:`KNNForwardModel`: ``qdd = f_FD(q, qd, tau)`` from standardized ``(q, q̇, τ)`` (the forward map of eq. 3
  learned directly, as SE_FD does, section 2.3), ``dynamics = "forward"``.

Fitted attributes: ``k_`` (the chosen number of neighbours), ``weights_`` (``"uniform"`` or ``"distance"``),
``cv_scores_`` (``(len(k_candidates), len(weight_options))`` mean validation nMSE, NaN for a ``k`` larger than
a fold's training set), ``x_mean_``/``x_scale_`` (the training inputs' statistics), ``x_train_``/``y_train_``.
A model saves and loads through :class:`~i2f_tutorial.protocols.PersistentModel` (:func:`~i2f_tutorial.protocols.load_model`):
the file holds the training arrays, the statistics and the choice, never a pickled scikit-learn object; the
regressor is refitted from them on load, so the loaded model predicts bit-identically.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar, Sequence

import numpy as np
import numpy.typing as npt

from .._checks import as_batches, check_bool, check_dataset_robot, check_number, unbatch
from ..data import blocked_folds
from ..protocols import PersistentModel, check_saved_robot, robot_identity

if TYPE_CHECKING:
    from ..data import Dataset

__all__ = ["KNNInverseModel", "KNNForwardModel", "KNN_K_CANDIDATES", "KNN_WEIGHTS", "KNN_FORMAT", "blocked_folds"]

#: The numbers of neighbours cross-validation chooses from by default.
KNN_K_CANDIDATES: tuple[int, ...] = (1, 2, 3, 5, 10, 20, 50)
#: The neighbour weightings (scikit-learn's ``weights``): the plain average, or weighted by inverse distance.
KNN_WEIGHTS: tuple[str, ...] = ("uniform", "distance")
#: Version of a kNN model file's fields (``file_format``).
KNN_FORMAT = 1


def _standardize_stats(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column means and standard deviations of ``x`` (a constant column gets scale 1)."""
    mean = x.mean(axis=0)
    scale = x.std(axis=0)
    return mean, np.where(scale > 0, scale, 1.0)


def _regressor(k: int, weights: str, x: np.ndarray, y: np.ndarray) -> Any:
    """scikit-learn's :class:`~sklearn.neighbors.KNeighborsRegressor` with ``k`` and ``weights``, fitted on ``(x, y)``."""
    from sklearn.neighbors import KNeighborsRegressor

    return KNeighborsRegressor(n_neighbors=int(k), weights=weights).fit(x, y)


class _KNNModel(PersistentModel):
    """The shared part of :class:`KNNInverseModel` and :class:`KNNForwardModel` (inputs, target and dynamics differ)."""

    file_format: ClassVar[int] = KNN_FORMAT
    _abstract_model: ClassVar[bool] = True
    dynamics: ClassVar[str] = ""
    _inputs: ClassVar[tuple[str, str, str]] = ("q", "qd", "qdd")
    _target: ClassVar[str] = "tau"

    def __init__(self, robot: Any, *, k_candidates: Sequence[int] = KNN_K_CANDIDATES,
                 weight_options: Sequence[str] = KNN_WEIGHTS, n_folds: int = 5, gap_seconds: float = 0.25,
                 check_robot: bool = True) -> None:
        if not hasattr(robot, "dof"):
            raise TypeError(f"robot must be a Robot or a black box (robots.black_box), with dof; got {type(robot).__name__}")
        self.robot = robot
        self.n = int(robot.dof)
        if isinstance(k_candidates, (str, bytes)) or not hasattr(k_candidates, "__iter__"):
            raise TypeError(f"k_candidates must be a sequence of positive integers, got {k_candidates!r}")
        ks = [check_number("k_candidates", k, low=1, strict=False, integer=True) for k in k_candidates]
        if not ks or len(set(ks)) != len(ks):
            raise ValueError(f"k_candidates must be a non-empty sequence of distinct positive integers, got {k_candidates!r}")
        self.k_candidates = tuple(sorted(ks))
        if isinstance(weight_options, str) or not hasattr(weight_options, "__iter__"):
            raise TypeError(f"weight_options must be a sequence drawn from {KNN_WEIGHTS}, got {weight_options!r}")
        ws = tuple(weight_options)
        if not ws or len(set(ws)) != len(ws) or any(w not in KNN_WEIGHTS for w in ws):
            raise ValueError(f"weight_options must be distinct names from {KNN_WEIGHTS}, got {weight_options!r}")
        self.weight_options = ws
        self.n_folds = check_number("n_folds", n_folds, low=2, strict=False, integer=True)
        self.gap_seconds = check_number("gap_seconds", gap_seconds, low=0.0, strict=False)
        self.check_robot = check_bool("check_robot", check_robot)
        self.k_: int | None = None
        self._knn: Any = None

    # -- fitting -----------------------------------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if self._knn is None:
            raise RuntimeError(f"{type(self).__name__} is not fitted: call fit(dataset) first")

    def _xy(self, dataset: "Dataset") -> tuple[np.ndarray, np.ndarray]:
        if not all(hasattr(dataset, k) for k in self._inputs + (self._target,)):
            raise TypeError(f"{type(self).__name__}.fit takes a Dataset (attributes {', '.join(self._inputs)}, "
                            f"{self._target}; i2f_tutorial.data.Dataset), got {type(dataset).__name__}")
        check_dataset_robot(self.robot, dataset, type(self).__name__, fingerprint=self.check_robot)
        names = self._inputs + (self._target,)
        arrays, _ = as_batches(self.n, **{k: getattr(dataset, k) for k in names})
        return np.hstack(arrays[:3]), arrays[3]

    def fit(self, dataset: "Dataset") -> "_KNNModel":
        """Choose ``k`` and the weighting by blocked cross-validation on ``dataset``, then fit on all of it.

        For every candidate ``(k, weights)`` the score is the mean over the folds (:func:`blocked_folds`, purge
        gap ``gap_seconds`` at the data set's ``rate``, shrunk where it would leave a fold without training samples,
        ``folds_gap_`` the samples used; a strided subset keeps its original ``rate``, so its gap is conservative)
        of the validation nMSE (mean squared error over the targets'
        variance, averaged over joints), each fold standardizing its inputs with its own training samples'
        statistics; a ``k`` larger than some fold's training set is not scored (NaN). The lowest score wins
        (ties: the smaller ``k``, then the order of ``weight_options``); the final regressor is fitted on every
        sample of ``dataset``, standardized with its statistics (``x_mean_``, ``x_scale_``).

        Args:
            dataset: a :class:`~i2f_tutorial.data.Dataset` of the robot's DoF (its ``rate`` sets the gap).
        Returns:
            ``self``.
        Raises:
            TypeError: not a Dataset. ValueError: another DoF or robot, non-finite data, fewer samples than
                ``n_folds``, or no candidate ``k`` that every fold's training set can serve.
        """
        x, y = self._xy(dataset)
        N = len(x)
        if N < self.n_folds:
            raise ValueError(f"{type(self).__name__}.fit needs at least n_folds = {self.n_folds} samples for its "
                             f"cross-validation, got {N}")
        rate = float(getattr(dataset, "rate", 0.0) or 0.0)
        gap = int(round(self.gap_seconds * rate)) if np.isfinite(rate) and rate > 0 else 0
        gap = min(gap, max(0, (N - int(np.ceil(N / self.n_folds))) // 2 - 1))  # keep each fold some training samples
        folds = blocked_folds(N, self.n_folds, gap)
        smallest = min(len(tr) for tr, _ in folds)
        if self.k_candidates[0] > smallest:
            raise ValueError(f"every k candidate {self.k_candidates} exceeds the smallest fold's {smallest} training "
                             f"samples (of {N}): give more samples or smaller k_candidates")
        scores = np.full((len(self.k_candidates), len(self.weight_options)), np.nan)
        for a, k in enumerate(self.k_candidates):
            if k > smallest:
                continue
            for b, w in enumerate(self.weight_options):
                fold_scores = []
                for tr, va in folds:
                    mean, scale = _standardize_stats(x[tr])
                    reg = _regressor(k, w, (x[tr] - mean) / scale, y[tr])
                    err = reg.predict((x[va] - mean) / scale) - y[va]
                    var = y[va].var(axis=0)
                    var = np.where(var > 0, var, 1.0)
                    fold_scores.append(float(np.mean(np.mean(err ** 2, axis=0) / var)))
                scores[a, b] = float(np.mean(fold_scores))
        best = int(np.nanargmin(scores))  # row-major: the smaller k first, then the weighting's order
        a, b = np.unravel_index(best, scores.shape)
        self.cv_scores_ = scores
        self.folds_gap_ = int(gap)
        self.x_train_, self.y_train_ = x, y
        self.x_mean_, self.x_scale_ = _standardize_stats(x)
        self._set_choice(int(self.k_candidates[a]), str(self.weight_options[b]))
        return self

    def _set_choice(self, k: int, weights: str) -> None:
        self.k_, self.weights_ = int(min(k, len(self.x_train_))), weights
        self._knn = _regressor(self.k_, self.weights_, (self.x_train_ - self.x_mean_) / self.x_scale_, self.y_train_)

    def _predict(self, arrays: dict) -> np.ndarray:
        self._check_fitted()
        (a, b, c), one = as_batches(self.n, **arrays)
        x = np.hstack([a, b, c])
        return unbatch(np.asarray(self._knn.predict((x - self.x_mean_) / self.x_scale_), dtype=np.float64)
                       .reshape(len(x), self.n), one)

    # -- the files (PersistentModel) ---------------------------------------------------------------------------
    def _file_state(self) -> dict:
        import torch

        if self._knn is None:
            raise ValueError(f"this {type(self).__name__} is not fitted yet: nothing to save (call fit(dataset) first)")
        t = lambda v: torch.from_numpy(np.ascontiguousarray(v, dtype=np.float64))  # noqa: E731
        return {"robot": robot_identity(self.robot),
                "init": {"k_candidates": list(self.k_candidates), "weight_options": list(self.weight_options),
                         "n_folds": self.n_folds, "gap_seconds": self.gap_seconds, "check_robot": self.check_robot},
                "k": self.k_, "weights": self.weights_, "folds_gap": self.folds_gap_, "cv_scores": t(self.cv_scores_),
                "x_train": t(self.x_train_), "y_train": t(self.y_train_), "x_mean": t(self.x_mean_),
                "x_scale": t(self.x_scale_)}

    def save(self, path: Any) -> None:
        """Write the fitted model to ``path`` (a file name or a binary file object): the shared header
        (:func:`~i2f_tutorial.protocols.model_file_header`), the robot's identity, the constructor's options, the
        training arrays and statistics, ``k_``, ``weights_`` and ``cv_scores_`` (tensors and plain values only).

        Raises:
            ValueError: the model is not fitted.
        """
        super().save(path)

    @classmethod
    def load(cls, path: Any, robot: Any, device: str = "cpu") -> Any:
        """The fitted model in ``path`` for ``robot`` (``device``: accepted like the other models' loaders; kNN
        runs on the CPU): the regressor refitted from the stored training arrays, so it predicts bit-identically.

        Raises:
            ValueError: not a kNN model file, another class or format, or another robot (DoF, joint types,
                fingerprint).
        """
        return super().load(path, robot, device=device)

    @classmethod
    def _from_file(cls, state: dict, path: Any, robot: Any, device: str = "cpu") -> Any:
        if not hasattr(robot, "dof"):
            raise TypeError(f"robot must be a Robot or a black box, got {type(robot).__name__}")
        check_saved_robot(state["robot"], robot, path)
        model = cls(robot, **state["init"])
        model.cv_scores_ = state["cv_scores"].numpy()
        model.folds_gap_ = int(state["folds_gap"])
        model.x_train_, model.y_train_ = state["x_train"].numpy(), state["y_train"].numpy()
        model.x_mean_, model.x_scale_ = state["x_mean"].numpy(), state["x_scale"].numpy()
        model._set_choice(int(state["k"]), str(state["weights"]))
        return model


class KNNInverseModel(_KNNModel):
    """Inverse dynamics ``tau = f(q, qd, qdd)`` (eq. 1's map, no structure) by k nearest neighbours.

    The inputs ``(q, q̇, q̈)`` are standardized with the training statistics; ``k`` (from ``k_candidates``) and
    the weighting (from ``weight_options``) are chosen by blocked cross-validation on the training data
    (:meth:`fit`). An inverse-dynamics callable (``dynamics = "inverse"``): Inverse2Forward queries it at the
    ``n + 2`` sets of eqs. 7-9 like any model; with a piecewise-constant map the differences ``B̂_ij`` are mostly
    zero, so expect poor (and often singular) forward dynamics: the honest floor of a model without structure.

    Args:
        robot: the :class:`~i2f_tutorial.robots.Robot` or a black box (:func:`~i2f_tutorial.robots.black_box`):
            its DoF, and the fingerprint the data must carry.
        k_candidates: the numbers of neighbours to choose from (default :data:`KNN_K_CANDIDATES`).
        weight_options: the weightings to choose from, ``"uniform"`` and/or ``"distance"`` (default both).
        n_folds: the blocks of the cross-validation (>= 2).
        gap_seconds: the purge gap on each side of a validation block, seconds at the data's rate (default 0.25 s,
            about the reach of the logs' zero-phase q̈ filter).
        check_robot: refuse data whose fingerprint is another robot's (False: only the DoF are checked).
    """

    dynamics: ClassVar[str] = "inverse"
    _inputs = ("q", "qd", "qdd")
    _target = "tau"

    def predict(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """Predicted torques, the (weighted) mean of the ``k_`` nearest training torques, shape ``(T, n)`` (or ``(n,)``).

        Raises:
            RuntimeError: not fitted. ValueError: bad shapes, another DoF, NaN or inf.
        """
        return self._predict({"q": q, "qd": qd, "qdd": qdd})

    def __call__(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """Same as :meth:`predict` (an inverse-dynamics callable for Inverse2Forward)."""
        return self.predict(q, qd, qdd)


class KNNForwardModel(_KNNModel):
    """Forward dynamics ``qdd = f_FD(q, qd, tau)`` learned directly (eq. 3's map, as SE_FD, section 2.3) by k nearest
    neighbours.

    The inputs ``(q, q̇, τ)`` (measured torques) are standardized with the training statistics; ``k`` and the
    weighting are chosen by blocked cross-validation on the training data (:meth:`fit`). ``dynamics = "forward"``.
    Arguments as :class:`KNNInverseModel`.
    """

    dynamics: ClassVar[str] = "forward"
    _inputs = ("q", "qd", "tau")
    _target = "qdd"

    def predict(self, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike, return_var: bool = False) -> np.ndarray:
        """Predicted accelerations, the (weighted) mean of the ``k_`` nearest training q̈, shape ``(T, n)`` (or ``(n,)``).

        Args:
            q, qd, tau: positions, velocities, torques, ``(T, n)`` or ``(n,)``.
            return_var: must be False: a kNN regressor has no predictive variance.
        Raises:
            RuntimeError: not fitted. ValueError: bad shapes, another DoF, NaN or inf, or ``return_var=True``.
        """
        if check_bool("return_var", return_var):
            raise ValueError("KNNForwardModel has no predictive variance: call predict(q, qd, tau) without return_var")
        return self._predict({"q": q, "qd": qd, "tau": tau})

    def __call__(self, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike) -> np.ndarray:
        """Same as :meth:`predict`."""
        return self.predict(q, qd, tau)
