"""Which robot an experiment runs on: one of the paper's by name, or your own from a URDF file.

A :class:`RobotSpec` is plain data (JSON-friendly, :meth:`RobotSpec.as_dict`), so it enters the
cache key of an experiment without loading anything; :meth:`RobotSpec.load` builds the
:class:`~i2f_tutorial.robots.Robot` when a setting is computed::

    RobotSpec(name="panda").load(dof=3)                       # robots.load("panda", dof=3)
    RobotSpec(urdf="my_arm.urdf", package_dirs=("/opt/ws/src",)).load(dof=2)  # its first 2 joints
"""
from __future__ import annotations

import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Sequence

from .. import robots

if TYPE_CHECKING:
    from ..robots import Robot

__all__ = ["RobotSpec"]

#: DoFs :func:`i2f_tutorial.robots.load` accepts per named robot (PANDA: its first 1..7 arm
#: joints active; the UR10: all 6).
NAMED_DOFS: dict[str, tuple[int, ...]] = {"panda": tuple(range(1, 8)), "ur10": (6,)}


@dataclass(frozen=True)
class RobotSpec:
    """A robot by name (:data:`i2f_tutorial.robots.ROBOTS`) or by URDF file (:func:`~i2f_tutorial.robots.from_urdf`).

    Exactly one of ``name`` and ``urdf`` is given.

    Attributes:
        name: ``"panda"`` or ``"ur10"`` (example-robot-data, :func:`~i2f_tutorial.robots.load`).
        urdf: path of a URDF file (:func:`~i2f_tutorial.robots.from_urdf`).
        package_dirs: folders that ``package://`` mesh paths resolve against (URDF only; empty:
            next to the URDF).
        active_joints: names of the joints that may be active, in the order a DoF sweep
            activates them (URDF only; None: every joint of the URDF, in its order).
        q_locked: where the locked joints sit (URDF only): joint name -> value, or the full
            configuration (one value per URDF joint); None: the middle of each joint's range.
    """

    name: str | None = None
    urdf: str | None = None
    package_dirs: tuple[str, ...] = ()
    active_joints: tuple[str, ...] | None = None
    q_locked: Mapping[str, float] | tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if (self.name is None) == (self.urdf is None):
            raise ValueError(f"give a robot name ({robots.ROBOTS}) or a urdf path, exactly one; got name={self.name!r}, "
                             f"urdf={self.urdf!r}")
        if self.name is not None:
            if not isinstance(self.name, str) or self.name.lower() not in robots.ROBOTS:
                raise ValueError(f"unknown robot {self.name!r}; known robots: {robots.ROBOTS} "
                                 "(or a URDF: RobotSpec(urdf=...))")
            if self.package_dirs or self.active_joints is not None or self.q_locked is not None:
                raise ValueError("package_dirs, active_joints and q_locked apply to a URDF robot only")
            object.__setattr__(self, "name", self.name.lower())
            return
        object.__setattr__(self, "urdf", str(self.urdf))
        dirs = (self.package_dirs,) if isinstance(self.package_dirs, (str, Path)) else self.package_dirs
        object.__setattr__(self, "package_dirs", tuple(str(p) for p in dirs))
        if self.active_joints is not None:
            if isinstance(self.active_joints, str) or not self.active_joints:
                raise ValueError(f"active_joints must be a non-empty sequence of joint names, got {self.active_joints!r}")
            object.__setattr__(self, "active_joints", tuple(str(j) for j in self.active_joints))
        if isinstance(self.q_locked, Mapping):
            object.__setattr__(self, "q_locked", {str(k): float(v) for k, v in self.q_locked.items()})
        elif self.q_locked is not None:
            object.__setattr__(self, "q_locked", tuple(float(v) for v in self.q_locked))

    @classmethod
    def of(cls, robot: "str | RobotSpec | Mapping[str, Any]") -> "RobotSpec":
        """A spec from a robot name, a spec (returned as is) or an :meth:`as_dict` dict."""
        if isinstance(robot, RobotSpec):
            return robot
        if isinstance(robot, str):
            return cls(name=robot)
        if isinstance(robot, Mapping):
            return cls(**robot)
        raise TypeError(f"robot must be a name {robots.ROBOTS}, a RobotSpec or its dict, got {type(robot).__name__}")

    @property
    def label(self) -> str:
        """Short name for printed output: the robot's name or the URDF file's stem."""
        return self.name if self.name is not None else Path(self.urdf).stem

    def as_dict(self) -> dict:
        """JSON-friendly dict of every field (what enters the cache key)."""
        q = dict(self.q_locked) if isinstance(self.q_locked, Mapping) else (
            None if self.q_locked is None else list(self.q_locked))
        return {"name": self.name, "urdf": self.urdf, "package_dirs": list(self.package_dirs),
                "active_joints": None if self.active_joints is None else list(self.active_joints), "q_locked": q}

    def check(self) -> None:
        """Raise ValueError if the URDF file is missing (a named robot is checked on construction)."""
        if self.urdf is not None and not Path(self.urdf).is_file():
            raise ValueError(f"URDF file not found: {self.urdf}")

    def joint_names(self) -> tuple[str, ...]:
        """The joints a DoF sweep activates one after the other (URDF robots; reads the URDF, no meshes)."""
        if self.name is not None:
            raise ValueError(f"joint_names is for URDF robots; {self.name!r} has the DoFs {NAMED_DOFS.get(self.name)}")
        if self.active_joints is not None:
            return self.active_joints
        import pinocchio as pin

        self.check()
        model = pin.buildModelFromUrdf(self.urdf)
        return tuple(model.names[i] for i in range(1, model.njoints))

    def dof_choices(self) -> tuple[int, ...]:
        """The numbers of active joints :meth:`load` accepts as ``dof``."""
        if self.name is not None:
            return NAMED_DOFS.get(self.name) or (robots.load(self.name).dof,)
        return tuple(range(1, len(self.joint_names()) + 1))

    def load(self, dof: int | None = None) -> "Robot":
        """The robot, with its first ``dof`` joints active (None: all of them; PANDA: 7).

        Named robots go through :func:`~i2f_tutorial.robots.load` (``dof`` as there); a URDF
        robot through :func:`~i2f_tutorial.robots.from_urdf` with the first ``dof`` of
        :meth:`joint_names` active and the others locked at ``q_locked``.
        """
        if self.name is not None:
            return robots.load(self.name, dof=dof)
        self.check()
        active: Sequence[str] | None = self.active_joints
        if dof is not None:
            names = self.joint_names()
            if isinstance(dof, bool) or not isinstance(dof, numbers.Integral) or not 1 <= dof <= len(names):
                raise ValueError(f"dof must be an integer in 1..{len(names)} for {self.label}, got {dof!r}")
            active = names[: int(dof)]
        q_locked = None if self.q_locked is None else (
            dict(self.q_locked) if isinstance(self.q_locked, Mapping) else list(self.q_locked))
        return robots.from_urdf(self.urdf, package_dirs=list(self.package_dirs) or None,
                                active_joints=None if active is None else list(active), q_locked=q_locked)
