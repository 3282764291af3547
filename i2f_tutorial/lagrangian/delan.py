"""DeLaN: Deep Lagrangian Networks (Lutter, Ritter and Peters, ICLR 2019) as a learned inverse model.

The inertia is positive definite by construction: ``B(q) = L(q) L(q)ᵀ + εI`` with ``L(q)`` lower triangular,
the output of a network of q (its diagonal through a softplus plus a small offset, so positive); the potential
energy ``V(q)`` is a second network. The torques are the Euler-Lagrange equations of ``T − V`` with
``T = ½ q̇ᵀ B(q) q̇`` (eq. 1 of the paper reproduced; eq. 4 of Lutter et al.):

    τ = B(q) q̈ + Ḃ(q) q̇ − ½ ∂/∂q (q̇ᵀ B(q) q̇) + ∂V/∂q + F(q̇),

with ``Ḃ q̇ = Σ_k ∂B/∂q_k q̇_k q̇`` and, optionally, a learned friction per joint ``F_j = f_v,j q̇_j +
f_c,j tanh(q̇_j / v_s)`` whose coefficients are non-negative (softplus). All the derivatives come from torch
autograd (``torch.autograd.grad`` with ``create_graph`` while training), so the components of eqs. 7-9 are the
model's own: ``ĝ = ∂V/∂q``, ``B̂ = L Lᵀ + εI``, ``n̂ = τ(q, q̇, 0)``, and ``τ̂ = B̂ q̈ + n̂`` exactly (the torques
are computed from them). Inverse2Forward (Algorithm 1) then always finds a positive-definite ``B̂``.

The model needs the DoF and the joint types only (a :func:`~i2f_tutorial.robots.black_box` robot will do): a
revolute joint enters the networks as ``(cos q, sin q)``, a prismatic one as its standardized position.
"""
from __future__ import annotations

import math
import time
import warnings
from typing import Any, Callable, Sequence

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from tqdm import tqdm

from .._checks import as_batch, as_batches, check_bool, check_number, check_seed, unbatch
from ._base import EnergyModel, robot_joints
from ._features import JOINT_TYPES
from ..protocols import keep_fit_sample

__all__ = ["DeLaNModel", "ACTIVATIONS", "DIAGONAL_OFFSET", "SIGN_SPEED"]

#: The networks' hidden activations by name: smooth, since the torques hold the first derivatives of the networks
#: and training differentiates those once more.
ACTIVATIONS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {"softplus": F.softplus, "tanh": torch.tanh,
                                                                  "sin": torch.sin}
#: The offset added to the softplus of L's diagonal (in the network's units, before the per-joint scale).
DIAGONAL_OFFSET = 1e-3
#: The smoothing speed ``v_s`` of the Coulomb term ``tanh(q̇ / v_s)``, rad/s (as :class:`~i2f_tutorial.kernels.GIPFrictionKernel`).
SIGN_SPEED = 0.05
#: The scale of the output layers' initial weights relative to Xavier's (small: a near-constant B̂ and V̂ at first).
HEAD_GAIN = 0.1
_CHUNK = 4096  # samples per prediction pass


def _inv_softplus(y: float) -> float:
    return float(math.log(math.expm1(y)))


def _torch_device(device: Any) -> torch.device:
    try:
        return torch.device(device)
    except (TypeError, RuntimeError, ValueError) as err:
        raise ValueError(f"device must be a torch device such as 'cpu' or 'cuda', got {device!r}") from err


class DeLaNModel(EnergyModel):
    """Deep Lagrangian Network (Lutter et al., ICLR 2019): inverse dynamics ``τ(q, q̇, q̈)`` from two networks of q,
    ``L(q)`` (``B = L Lᵀ + εI``) and ``V(q)``, through the Euler-Lagrange equations (see the module).

    Fitting (:meth:`fit`): Adam on the mean squared torque error over the torques standardized per joint,
    mini-batches of ``batch_size`` samples drawn with the seed (the initial weights too), so a fit is
    deterministic. The networks work in scaled units: ``L = diag(s_B) L_net`` with ``s_B,j = sqrt(σ_τ,j / σ_q̈,j)``
    and ``V = s_V V_net`` with ``s_V`` the RMS torque std (N·m), from the training set.

    Args:
        robot: anything with ``dof`` and ``joint_types`` (revolute or prismatic joints), e.g. a
            :class:`~i2f_tutorial.robots.Robot` or a :func:`~i2f_tutorial.robots.black_box` robot.
        hidden: the widths of the hidden layers of each network (L's and V's), e.g. ``(64, 64)``.
        activation: a name of :data:`ACTIVATIONS` (``"softplus"``, ``"tanh"``, ``"sin"``); tanh by default (on 800
            samples of the 2-DoF PANDA, 400 steps: held-out torque nMSE 0.020 and 0.0009 per joint, softplus's
            0.21 and 0.0025).
        epsilon: ε of ``B = L Lᵀ + εI`` (kg·m²): the smallest eigenvalue of B̂ is at least ε.
        iterations: Adam steps. lr: Adam's learning rate. batch_size: samples per step (all of them when fewer).
        weight_decay: Adam's L2 weight decay. seed: the seed of the initial weights and of the mini-batches.
        friction: learn a viscous and a (smooth) Coulomb friction coefficient per joint, non-negative.
        progress: a tqdm bar over the Adam steps. device: the torch device of the computations (float64).

    Fitted attributes: ``weights_`` (name -> tensor: the networks' and friction's raw parameters),
    ``position_offset_``, ``position_scale_`` (n,) (the prismatic joints' standardization), ``torque_scale_``
    (n,) σ_τ, ``velocity_scale_`` (n,) σ_q̇ (the viscous coefficients' unit, σ_τ / σ_q̇), ``inertia_scale_`` (n,)
    s_B, ``energy_scale_`` s_V, ``loss_history_`` (standardized MSE per step),
    ``timings_`` (s: the training under ``"hyperparameters"``, ``"posterior"`` 0: there is none; one entry, all
    joints at once, as LIP's).

    A subclass may replace the networks: ``_cholesky(q) -> L`` ``(T, n, n)`` lower triangular (B = L Lᵀ + εI),
    ``_potential(q) -> V`` ``(T,)`` and ``_friction(qd) -> F`` ``(T, n)``, torch functions of ``(T, n)`` tensors;
    the tests check the Euler-Lagrange machinery against Pinocchio that way.
    """

    dynamics = "inverse"

    def __init__(self, robot: Any, *, hidden: Sequence[int] = (64, 64), activation: str = "tanh",
                 epsilon: float = 1e-3, iterations: int = 2000, lr: float = 3e-3, batch_size: int = 512,
                 weight_decay: float = 0.0, seed: int = 0, friction: bool = True, progress: bool = True,
                 device: str = "cpu") -> None:
        dof, types = robot_joints(robot)
        bad = [t for t in types if t not in JOINT_TYPES]
        if bad:
            raise ValueError(f"DeLaNModel takes {JOINT_TYPES} joints; the robot has {bad}")
        self.robot = robot
        self.dof = int(dof)
        self.joint_types = tuple(types)
        if isinstance(hidden, (str, bytes)) or not isinstance(hidden, (Sequence, np.ndarray)) or len(hidden) == 0:
            raise TypeError(f"hidden must be a non-empty sequence of layer widths such as (64, 64), got {hidden!r}")
        self.hidden = tuple(int(check_number("hidden width", h, low=0, integer=True)) for h in hidden)
        if not isinstance(activation, str) or activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        self.activation = activation
        self.epsilon = check_number("epsilon", epsilon, low=0.0)
        self.iterations = int(check_number("iterations", iterations, low=0, strict=False, integer=True))
        self.lr = check_number("lr", lr, low=0.0)
        self.batch_size = int(check_number("batch_size", batch_size, low=0, integer=True))
        self.weight_decay = check_number("weight_decay", weight_decay, low=0.0, strict=False)
        self.seed = check_seed("seed", seed)
        self.friction = check_bool("friction", friction)
        self.progress = check_bool("progress", progress)
        self.device = str(_torch_device(device))
        self._live: dict[str, torch.Tensor] | None = None  # the parameters being trained
        self._cache: tuple[Any, dict[str, torch.Tensor]] | None = None
        n = self.dof
        rows, cols = np.tril_indices(n, -1)
        self._off = (rows.tolist(), cols.tolist())

    # -- the parameters --------------------------------------------------------------------------
    @property
    def _dev(self) -> torch.device:
        return torch.device(self.device)

    def _tensor(self, a: Any) -> torch.Tensor:
        return torch.as_tensor(np.asarray(a, dtype=np.float64), dtype=torch.float64, device=self._dev)

    def _check_fitted(self) -> None:
        if not hasattr(self, "weights_"):
            raise ValueError("this DeLaNModel is not fitted yet: call fit(dataset) first")

    def _params(self) -> dict[str, torch.Tensor]:
        if self._live is not None:
            return self._live
        self._check_fitted()
        if self._cache is None or self._cache[0] is not self.weights_:
            self._cache = (self.weights_, {k: v.to(self._dev, torch.float64) for k, v in self.weights_.items()})
        return self._cache[1]

    def _input_dim(self) -> int:
        return sum(2 if t == "revolute" else 1 for t in self.joint_types)

    def _init_weights(self, gen: torch.Generator) -> dict[str, torch.Tensor]:
        n, m = self.dof, self.dof * (self.dof - 1) // 2
        out: dict[str, torch.Tensor] = {}

        def layer(name: str, fan_in: int, fan_out: int, bias: float = 0.0, gain: float = 1.0) -> None:
            std = gain * math.sqrt(2.0 / (fan_in + fan_out))  # Xavier normal
            out[f"{name}.weight"] = torch.randn(fan_out, fan_in, generator=gen, dtype=torch.float64) * std
            out[f"{name}.bias"] = torch.full((fan_out,), float(bias), dtype=torch.float64)

        for net in ("L", "V"):
            width = self._input_dim()
            for i, h in enumerate(self.hidden):
                layer(f"{net}.{i}", width, h)
                width = h
            if net == "L":
                # small heads: at first L_net ≈ I and V ≈ 0, so the first torques are ≈ diag(s_B²) q̈
                layer("L.diag", width, n, bias=_inv_softplus(1.0 - DIAGONAL_OFFSET), gain=HEAD_GAIN)
                layer("L.off", width, m, gain=HEAD_GAIN)
            else:
                layer("V.out", width, 1, gain=HEAD_GAIN)
        if self.friction:
            out["friction.viscous"] = torch.full((n,), _inv_softplus(0.01), dtype=torch.float64)
            out["friction.coulomb"] = torch.full((n,), _inv_softplus(0.01), dtype=torch.float64)
        return {k: v.to(self._dev) for k, v in out.items()}

    # -- the networks ----------------------------------------------------------------------------
    def _features(self, q: torch.Tensor) -> torch.Tensor:
        """``(T, d)``: ``(cos q_j, sin q_j)`` for a revolute joint, ``(q_j − μ_j) / σ_j`` for a prismatic one."""
        off, scale = self._tensor(self.position_offset_), self._tensor(self.position_scale_)
        cols = []
        for j, t in enumerate(self.joint_types):
            if t == "revolute":
                cols += [torch.cos(q[:, j]), torch.sin(q[:, j])]
            else:
                cols.append((q[:, j] - off[j]) / scale[j])
        return torch.stack(cols, dim=1)

    def _trunk(self, net: str, x: torch.Tensor, p: dict[str, torch.Tensor]) -> torch.Tensor:
        act = ACTIVATIONS[self.activation]
        for i in range(len(self.hidden)):
            x = act(x @ p[f"{net}.{i}.weight"].T + p[f"{net}.{i}.bias"])
        return x

    def _cholesky(self, q: torch.Tensor) -> torch.Tensor:
        """``L(q)`` ``(T, n, n)``, lower triangular with a positive diagonal: ``diag(s_B) L_net(q)``."""
        p, n = self._params(), self.dof
        h = self._trunk("L", self._features(q), p)
        diag = F.softplus(h @ p["L.diag.weight"].T + p["L.diag.bias"]) + DIAGONAL_OFFSET
        L = torch.diag_embed(diag)
        if n > 1:
            off = h @ p["L.off.weight"].T + p["L.off.bias"]
            rows, cols = self._off
            L = L.index_put((torch.arange(q.shape[0], device=q.device)[:, None],
                             torch.as_tensor(rows, device=q.device)[None, :],
                             torch.as_tensor(cols, device=q.device)[None, :]), off)
        return self._tensor(self.inertia_scale_)[:, None] * L

    def _potential(self, q: torch.Tensor) -> torch.Tensor:
        """``V(q)`` ``(T,)``, J: ``s_V V_net(q)``."""
        p = self._params()
        h = self._trunk("V", self._features(q), p)
        return float(self.energy_scale_) * (h @ p["V.out.weight"].T + p["V.out.bias"])[:, 0]

    def _friction(self, qd: torch.Tensor) -> torch.Tensor:
        """``F(q̇)`` ``(T, n)``: ``f_v q̇ + f_c tanh(q̇ / v_s)`` per joint (zero without ``friction``)."""
        if not self.friction:
            return torch.zeros_like(qd)
        fv, fc = self._friction_coefficients()
        return fv * qd + fc * torch.tanh(qd / SIGN_SPEED)

    def _friction_coefficients(self) -> tuple[torch.Tensor, torch.Tensor]:
        p, s = self._params(), self._tensor(self.torque_scale_)
        return (F.softplus(p["friction.viscous"]) * s / self._tensor(self.velocity_scale_),
                F.softplus(p["friction.coulomb"]) * s)

    def _inertia(self, q: torch.Tensor) -> torch.Tensor:
        L = self._cholesky(q)
        LLt = L @ L.transpose(1, 2)
        # symmetric to the last bit (a matmul need not be), so that the torques and the components share one B
        return 0.5 * (LLt + LLt.transpose(1, 2)) + self.epsilon * torch.eye(self.dof, dtype=L.dtype, device=L.device)

    # -- the Euler-Lagrange equations ------------------------------------------------------------
    def _terms(self, q: torch.Tensor, qd: torch.Tensor, *, create_graph: bool = False,
               gravity: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """``(B, n, g)`` at ``(q, q̇)``: ``B = L Lᵀ + εI``, ``n = Ḃ q̇ − ∂T/∂q + ∂V/∂q + F`` (g only with ``gravity``).

        One backward pass gives ``r(u) = ∂/∂q [uᵀ B q̇ − T + V] = J_pᵀ u − ∂T/∂q + ∂V/∂q`` (``p = B q̇``, u = 0) and
        a second one its derivative along q̇ in u, ``J_p q̇ = Ḃ q̇`` (the forward-mode product by double backward).
        """
        with torch.enable_grad():
            q = q.detach().requires_grad_(True)
            u = torch.zeros_like(q, requires_grad=True)
            B = self._inertia(q)
            V = self._potential(q)
            Bqd = torch.einsum("tij,tj->ti", B, qd)
            T = 0.5 * (qd * Bqd).sum()
            (r,) = torch.autograd.grad((u * Bqd).sum() - T + V.sum(), q, create_graph=True)
            (Bdot_qd,) = torch.autograd.grad(r, u, grad_outputs=qd, create_graph=create_graph, allow_unused=True)
            if Bdot_qd is None:
                Bdot_qd = torch.zeros_like(q)
            g = None
            if gravity:
                (g,) = torch.autograd.grad(V.sum(), q, create_graph=create_graph, allow_unused=True)
                g = torch.zeros_like(q) if g is None else g
        if not create_graph:
            r = r.detach()
        return B, Bdot_qd + r + self._friction(qd), g

    def _torques(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor, create_graph: bool = False) -> torch.Tensor:
        B, nh, _ = self._terms(q, qd, create_graph=create_graph)
        return torch.einsum("tij,tj->ti", B, qdd) + nh

    def _chunks(self, fn: Callable[..., tuple[torch.Tensor, ...]], *arrays: np.ndarray) -> list[np.ndarray]:
        outs: list[list[np.ndarray]] = []
        for r in range(0, arrays[0].shape[0], _CHUNK):
            res = fn(*(self._tensor(a[r : r + _CHUNK]) for a in arrays))
            outs.append([x.detach().cpu().numpy() for x in res])
        return [np.concatenate(parts) for parts in zip(*outs)]

    # -- fitting ---------------------------------------------------------------------------------
    def fit(self, dataset: Any) -> "DeLaNModel":
        """Train both networks (and the friction) on ``dataset``: Adam on the torques' MSE, standardized per joint.

        Args:
            dataset: a :class:`~i2f_tutorial.data.Dataset` of this robot (``q, qd, qdd, tau``, (N, n)).
        Returns:
            self.
        Raises:
            ValueError: the data set's DoF or robot differ from the model's, or it holds NaN or inf.
        """
        q, qd, qdd, tau = self._training_arrays(dataset)
        t0 = time.perf_counter()

        def spread(x: np.ndarray) -> np.ndarray:
            s = x.std(axis=0)
            return np.maximum(s, max(float(s.max()) * 1e-6, 1e-12))

        prism = np.array([t == "prismatic" for t in self.joint_types])
        self.position_offset_ = np.where(prism, q.mean(axis=0), 0.0)
        self.position_scale_ = np.where(prism, spread(q), 1.0)
        self.torque_scale_ = spread(tau)
        self.velocity_scale_ = spread(qd)
        self.inertia_scale_ = np.sqrt(self.torque_scale_ / spread(qdd))
        self.energy_scale_ = float(np.sqrt(np.mean(self.torque_scale_ ** 2)))
        gen = torch.Generator().manual_seed(self.seed)
        live = {k: v.requires_grad_(True) for k, v in self._init_weights(gen).items()}
        tq, tqd, tqdd, ttau = (self._tensor(a) for a in (q, qd, qdd, tau))
        inv_scale = 1.0 / self._tensor(self.torque_scale_)
        opt = torch.optim.Adam(list(live.values()), lr=self.lr, weight_decay=self.weight_decay)
        N, batch = q.shape[0], min(self.batch_size, q.shape[0])
        history: list[float] = []
        good = {k: v.detach().clone() for k, v in live.items()}
        self._live = live
        bar = tqdm(range(self.iterations), desc="DeLaN", disable=not self.progress, leave=False, mininterval=0.5)
        order, pos = torch.randperm(N, generator=gen), 0
        try:
            for it in bar:
                if pos + batch > N:
                    order, pos = torch.randperm(N, generator=gen), 0
                idx = order[pos : pos + batch].to(self._dev)
                pos += batch
                opt.zero_grad(set_to_none=True)
                err = (self._torques(tq[idx], tqd[idx], tqdd[idx], create_graph=True) - ttau[idx]) * inv_scale
                loss = (err ** 2).mean()
                val = float(loss.detach())
                if not math.isfinite(val):
                    warnings.warn(f"DeLaN: non-finite loss at Adam step {it}; stopping early with the last finite "
                                  "weights", RuntimeWarning, stacklevel=2)
                    break
                good = {k: v.detach().clone() for k, v in live.items()}
                history.append(val)
                loss.backward()
                opt.step()
                if it % 10 == 0:
                    bar.set_postfix(loss=f"{val:.4g}")
        finally:
            bar.close()
            self._live = None
        if history and len(history) == self.iterations:  # no failure: keep the weights after the last step
            good = {k: v.detach().clone() for k, v in live.items()}
        self.weights_ = {k: v.detach().cpu() for k, v in good.items()}
        self._cache = None
        self.loss_history_ = history
        # the experiments' timing split (as the GPs and LIP): the Adam steps are the one, gradient-based phase
        self.timings_ = {"hyperparameters": [time.perf_counter() - t0], "posterior": [0.0]}
        keep_fit_sample(self, dataset)  # the rows forward_model checks Inverse2Forward on
        return self

    # -- prediction ------------------------------------------------------------------------------
    def __call__(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """Torques ``τ̂ = B̂ q̈ + n̂`` from the Euler-Lagrange equations of the learned Lagrangian (eq. 1), ``(T, n)``.

        Raises:
            ValueError: not fitted, or inputs not of shape ``(T, n)`` (or with NaN/inf).
        """
        (q, qd, qdd), one = as_batches(self.dof, q=q, qd=qd, qdd=qdd)
        self._check_fitted()
        (tau,) = self._chunks(lambda a, b, c: (self._torques(a, b, c),), q, qd, qdd)
        return unbatch(tau, one)

    def predict(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike, return_var: bool = False) -> np.ndarray:
        """The torques, as :meth:`__call__` (the name the experiments' scoring uses for every inverse model).

        Raises:
            ValueError: ``return_var=True`` (a DeLaN has no posterior), or bad inputs as :meth:`__call__`.
        """
        if check_bool("return_var", return_var):
            raise ValueError("a DeLaNModel is a point estimate: it has no predictive variance (return_var=False)")
        return self(q, qd, qdd)

    def components(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(ĝ, B̂, n̂)`` of eqs. 7-9 from the networks: ``ĝ = ∂V/∂q``, ``B̂ = L Lᵀ + εI``, ``n̂ = τ̂(q, q̇, 0)``.

        Returns:
            ``(T, n)``, ``(T, n, n)`` (symmetric positive definite, eigenvalues >= ε), ``(T, n)``;
            ``B̂ q̈ + n̂`` is :meth:`__call__`'s torques.
        """
        (q, qd), _ = as_batches(self.dof, q=q, qd=qd)
        self._check_fitted()

        def parts(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, ...]:
            B, nh, g = self._terms(a, b, gravity=True)
            return g, B, nh

        g, B, nh = self._chunks(parts, q, qd)
        return g, B, nh

    def inertia(self, q: npt.ArrayLike) -> np.ndarray:
        """``B̂(q) = L(q) L(q)ᵀ + εI``, ``(T, n, n)``: symmetric positive definite by construction."""
        q, one = as_batch("q", q, self.dof)
        self._check_fitted()
        (B,) = self._chunks(lambda a: (self._inertia(a).detach(),), q)
        return unbatch(B, one)

    def energies(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """The kinetic and potential energies ``(T̂, V̂)``, J, each ``(T,)``: ``T̂ = ½ q̇ᵀ B̂(q) q̇`` and ``V̂(q)``
        (the Lagrangian ``T̂ − V̂`` of the model; V̂ up to a constant the torques do not determine)."""
        (q, qd), one = as_batches(self.dof, q=q, qd=qd)
        self._check_fitted()

        def both(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, ...]:
            with torch.no_grad():
                B = self._inertia(a)
                return 0.5 * torch.einsum("ti,tij,tj->t", b, B, b), self._potential(a)

        T, V = self._chunks(both, q, qd)
        return unbatch(T, one), unbatch(V, one)

    def kinetic_energy(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> np.ndarray:
        """``T̂(q, q̇) = ½ q̇ᵀ B̂(q) q̇``, J, ``(T,)`` (:meth:`energies`)."""
        return self.energies(q, qd)[0]

    def potential_energy(self, q: npt.ArrayLike) -> np.ndarray:
        """``V̂(q)``, J, ``(T,)`` (:meth:`energies`; up to a constant)."""
        q, one = as_batch("q", q, self.dof)
        return unbatch(self.energies(q, np.zeros_like(q))[1], one)

    def friction_coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """The learned ``(f_v, f_c)`` per joint, ``(n,)`` each, non-negative (N·m·s/rad and N·m); zeros without
        ``friction``: ``F_j = f_v,j q̇_j + f_c,j tanh(q̇_j / v_s)`` (:data:`SIGN_SPEED`)."""
        self._check_fitted()
        if not self.friction:
            return np.zeros(self.dof), np.zeros(self.dof)
        with torch.no_grad():
            fv, fc = self._friction_coefficients()
        return fv.cpu().numpy(), fc.cpu().numpy()

    # -- files -----------------------------------------------------------------------------------
    @classmethod
    def _from_file(cls, state: dict, path: Any, robot: Any, device: str | None = None) -> Any:
        model = super()._from_file(state, path, robot)
        if device is not None:
            model.device = str(_torch_device(device))
        return model

    def __repr__(self) -> str:
        return (f"DeLaNModel({getattr(self.robot, 'name', '?')!r}, dof={self.dof}, hidden={self.hidden}, "
                f"activation={self.activation!r}, friction={self.friction}, fitted={hasattr(self, 'weights_')})")
