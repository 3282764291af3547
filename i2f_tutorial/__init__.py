"""i2f_tutorial: forward dynamics from data-driven inverse dynamics learning.

The library under the book reproducing Dalla Libera, Giacomuzzo, Carli, Nikovski and
Romeres, *Forward Dynamics Estimation from Data-Driven Inverse Dynamics Learning*
(IFAC 2023). Public modules, in the order data flows through them:

- :mod:`i2f_tutorial.robots`: robots from example-robot-data or your URDF, batched
  Pinocchio dynamics (eqs. 1-3).
- :mod:`i2f_tutorial.data`: filtered-noise reference trajectories and data sets; data sets from
  a robot's log (``Dataset.from_arrays``).
- :mod:`i2f_tutorial.logs`: a log's validation, resampling and q̈ estimate (zero-phase filter).
- :mod:`i2f_tutorial.real_logs`: public logs of a real UR10 and a real Panda, by name.
- :mod:`i2f_tutorial.kernels`, :mod:`i2f_tutorial.gp`, :mod:`i2f_tutorial.models`: GP
  inverse-dynamics models (SE, GIP, semiparametric) and the forward-dynamics baseline SE_FD
  (section 2.2-2.3).
- :mod:`i2f_tutorial.lagrangian`: LIP, inverse dynamics from a learned Lagrangian (energies in GIP's
  position space; Giacomuzzo et al., T-RO 2024), its weight-space posterior; DeLaN (Lutter et al., ICLR 2019), networks
  of q for a positive-definite inertia and the potential energy.
- :mod:`i2f_tutorial.lse`: the same Lagrangian GP in function space, with GIP's (LIP) or SE kernels (LSE).
- :mod:`i2f_tutorial.inverse2forward`: Algorithm 1 (eqs. 7-9) for any inverse model.
- :mod:`i2f_tutorial.protocols`: what a model can do (inverse, structured, posterior, forward), and
  saving and loading any model (``load_model``).
- :mod:`i2f_tutorial.uncertainty`: calibration of predicted uncertainty on q̈ (coverage, NLPD).
- :mod:`i2f_tutorial.rollout`: fixed-step integration of true and learned forward dynamics,
  k-step prediction errors.
- :mod:`i2f_tutorial.control`: closed-loop simulation and model-predictive control (DDP) with
  any forward model.
- :mod:`i2f_tutorial.experiments`: the paper's two experiments, cached.
- :mod:`i2f_tutorial.estimators`: the estimators the book compares (names, labels, colours).
- :mod:`i2f_tutorial.animation`: meshcat animations recorded for a static book.
- :mod:`i2f_tutorial.plots`: matplotlib figures of data sets and rollouts.
- :mod:`i2f_tutorial.tables`: the chapters' tables, each built by one call.
- :mod:`i2f_tutorial.book`: page helpers of the chapters (tables, embedded animations, rollouts).
- :mod:`i2f_tutorial.runmode`: the smoke switch.

Submodules load on first use, so ``import i2f_tutorial`` stays light.
"""
from __future__ import annotations

import importlib
import os

# Torch's OpenMP threads spin-wait by default; on a shared 2-core machine that made one GIP
# fit 50x slower. Passive waiting costs nothing when the machine is idle. It only takes
# effect if set before torch loads (the submodules below import it lazily).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
__all__ = [
    "robots",
    "data",
    "logs",
    "real_logs",
    "kernels",
    "gp",
    "models",
    "lagrangian",
    "lse",
    "inverse2forward",
    "protocols",
    "uncertainty",
    "rollout",
    "control",
    "estimators",
    "experiments",
    "animation",
    "plots",
    "tables",
    "book",
    "runmode",
    "__version__",
]


def __getattr__(name):
    if name in __all__ and name != "__version__":
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
