"""The fields of a per-joint GP's model file (private; ``PerJointGP``'s hooks of :class:`~i2f_tutorial.protocols.PersistentModel`).

A model file (``torch.save``, loaded with ``weights_only=True``) begins with the header every model
file shares (:func:`~i2f_tutorial.protocols.model_file_header`: class, module, format) and holds the training config, the
kernel (a registered name, or the user's kernel instance pickled as bytes), the robot's identity
(name, joint names, parameter fingerprint) and, per joint, the GP's state, training inputs,
weights alpha (and a weight-space posterior's mean weights w, an inducing one's factors), jitter, the posterior's
method name (absent in older files: inferred from the fields) and target standardization, and the torch dtype the model computes in
(``"float64"`` when absent: files written before models had a ``dtype``).
"""
from __future__ import annotations

import pickle
from typing import TYPE_CHECKING, Any

import gpytorch
import torch

from ._config import TrainingConfig
from ..gp import JointGP, posterior_from_state

if TYPE_CHECKING:
    from ..robots import Robot

#: Version of the fields' layout (``PerJointGP.file_format``); files of another version are refused with a clear error.
FORMAT = 2


def robot_signature(robot: "Robot") -> dict:
    """What a prior mean depends on: inertial parameters and friction coefficients."""
    return {"parameters": torch.as_tensor(robot.parameters()), "viscous": torch.as_tensor(robot.viscous, dtype=torch.float64),
            "coulomb": torch.as_tensor(robot.coulomb, dtype=torch.float64)}


def _posterior_state(gp: JointGP) -> dict[str, Any]:
    """A joint's posterior fields for the file: tensors on the CPU, the inducing factors as a list."""
    st = gp.posterior.state()
    cpu = {k: (v.cpu() if isinstance(v, torch.Tensor) else [t.cpu() for t in v] if isinstance(v, tuple) else v)
           for k, v in st.items()}
    return {**cpu, "posterior": gp.posterior.method}


def file_state(model: Any) -> dict:
    """The fields of a fitted model's file beside the header (``PerJointGP._file_state``)."""
    nominal = model.nominal_robot
    return {
        "config": model.config.as_dict(),
        "dtype": str(model.dtype).removeprefix("torch."),
        "kernel": model.kernel_name if model._template is None else None,
        "kernel_pickle": None if model._template is None else pickle.dumps(model._template),
        "prior_mean": model.prior_mean,
        "robot": {"name": model.robot.name, "dof": model.n, "joint_types": list(model.robot.joint_types),
                  "joint_names": list(model.robot.joint_names), "fingerprint": model.robot.fingerprint},
        "nominal": None if nominal is None else robot_signature(nominal),
        "joints": [{"state": {k: v.cpu() for k, v in gp.state_dict().items()}, **_posterior_state(gp),
                    "y_mean": gp.y_mean, "y_scale": gp.y_scale, "noise_floor": gp.noise_floor} for gp in model.gps_],
        "loss_history": model.loss_history, "timings": model.timings_,
        "subset": torch.as_tensor(model.subset_),
        "joint_kernels": list(model.joint_kernels_) if model._template is None else None,
        "kernel_guard": list(model.kernel_guard_),
    }


def model_from_state(cls: type, state: dict, path: Any, robot: "Robot", nominal_robot: "Robot | None" = None, *,
                     kernel: gpytorch.kernels.Kernel | None = None, device: str = "cpu", dtype: str | None = None) -> Any:
    """A fitted ``cls`` model from the dict of its file, already checked to be of ``cls`` and :data:`FORMAT`
    (``PerJointGP._from_file``; see ``PerJointGP.load``)."""
    saved = state["robot"]
    if robot.dof != saved["dof"] or list(robot.joint_types) != saved["joint_types"]:
        raise ValueError(f"robot has {robot.dof} DoF {robot.joint_types}; the model was saved for "
                         f"{saved['name']!r} with {saved['dof']} DoF {tuple(saved['joint_types'])}")
    if robot.fingerprint != saved["fingerprint"]:
        raise ValueError(f"{path} holds a model of robot {saved['name']!r} (joints {saved['joint_names']}, fingerprint "
                         f"{saved['fingerprint']}); the robot given is {robot.name!r} (joints {robot.joint_names}, "
                         f"fingerprint {robot.fingerprint}): same DoF but other joints or parameters")
    if state["kernel"] is not None:
        spec = state["kernel"]
    else:
        spec = kernel if kernel is not None else pickle.loads(state["kernel_pickle"])
    model = cls(robot, spec, prior_mean=state["prior_mean"], nominal_robot=nominal_robot,
                config=TrainingConfig(**state["config"]), device=device,
                dtype=state.get("dtype", "float64") if dtype is None else dtype, progress=False)
    if state["nominal"] is not None:
        now = robot_signature(model.nominal_robot)
        if any(not torch.equal(now[k], state["nominal"][k]) for k in now):
            raise ValueError("the nominal robot's inertial parameters or friction differ from the saved ones: "
                             "pass the nominal_robot the model was trained with")
    gps, names = [], state.get("joint_kernels") or [model.kernel_name] * len(state["joints"])
    for i, js in enumerate(state["joints"]):
        to = {"device": model.device, "dtype": model.dtype}
        x_train = js["x_train"].to(**to)
        own = names[i] if names[i] != model.kernel_name else None  # a joint the kernel guard fitted with SE
        gp = JointGP(model._make_kernel(i, x_train[:2], x_train[:2, 0], own),
                     noise_floor=js.get("noise_floor", model.config.noise_floor / js["y_scale"]),  # per joint
                     noise_std=1.0).to(**to)
        gp.load_state_dict(js["state"])
        fields = {k: (v.to(**to) if isinstance(v, torch.Tensor) else tuple(t.to(**to) for t in v)
                      if isinstance(v, (list, tuple)) else v) for k, v in js.items()
                  if k not in ("state", "x_train", "noise_floor")}
        gp.posterior = posterior_from_state(gp.kernel, {**fields, "x_train": x_train}, noise_var=gp.noise_var)
        gp.y_mean, gp.y_scale = js["y_mean"], js["y_scale"]
        gps.append(gp)
    model.gps_, model.loss_history, model.timings_ = gps, state["loss_history"], state["timings"]
    model.jitter_ = [gp.jitter for gp in gps]
    model.subset_ = state["subset"].numpy()
    model.joint_kernels_ = list(names)
    model.kernel_guard_ = list(state.get("kernel_guard") or [None] * len(gps))
    return model


def save_state(model: Any, path: Any) -> None:
    """Write a fitted model to ``path``: ``model.save(path)`` (the name before the shared protocol)."""
    model.save(path)


def load_state(cls: type, path: Any, robot: "Robot", nominal_robot: "Robot | None" = None, **options: Any) -> Any:
    """A fitted ``cls`` model read from ``path``: ``cls.load(...)`` (the name before the shared protocol)."""
    return cls.load(path, robot, nominal_robot, **options)
