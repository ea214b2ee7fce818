"""Any MJCF model as a plant: :class:`MujocoPlant` steps it in MuJoCo, reading its state from named
scalar joints and its limits from the model; the cart-pole is one instance of it.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from rompla.plants.base import PlantBase, ProcessNoise

__all__ = ["MujocoPlant", "Scene", "StateVariable", "model_path"]


@dataclass(frozen=True)
class StateVariable:
    """One state dimension of a :class:`MujocoPlant`: a scalar joint's position or velocity."""

    name: str
    joint: str
    kind: str  # "pos" or "vel"

    def __post_init__(self) -> None:
        if self.kind not in ("pos", "vel"):
            raise ValueError(f"StateVariable.kind must be 'pos' or 'vel', got {self.kind!r}")


@dataclass(frozen=True)
class Scene:
    """Where a MuJoCo model's geoms are over a run, for drawing it.

    Attributes:
        names: (G,) the geoms' names (``geom<i>`` for an unnamed one).
        kinds: (G,) ``"capsule"``, ``"cylinder"``, ``"box"``, ``"sphere"`` or ``"ellipsoid"``.
        sizes: (G, 3) MuJoCo's geom sizes (radius and half-length; half-sizes; radii).
        rgba: (G, 4) the geoms' colours, 0-1.
        positions: (T, G, 3) world positions of the geoms' centres.
        rotations: (T, G, 3, 3) world orientations.
    """

    names: tuple[str, ...]
    kinds: tuple[str, ...]
    sizes: np.ndarray
    rgba: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray


_DRAWN = {
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
}
_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
_SCALAR_JOINTS = (_HINGE, _SLIDE)
_JOINT_TRANSMISSIONS = (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT))
_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS


def _load_model(model: str | os.PathLike | mujoco.MjModel) -> mujoco.MjModel:
    if isinstance(model, mujoco.MjModel):
        return model
    path = Path(model)
    if not path.is_file():
        raise FileNotFoundError(f"MJCF model file not found: {path}")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as err:  # mujoco reports XML and schema errors as ValueError
        raise ValueError(f"malformed MJCF model {path}: {err}") from err


class MujocoPlant(PlantBase):
    """Any MJCF model as a :class:`Plant`, its state read from named scalar joints.

    Limits come from the model: action bounds from ``actuator_ctrlrange``, the valid region from
    limited joints' ``jnt_range``; unlimited hinges are periodic.  The control period is
    ``frame_skip`` physics steps; ``frame_skip`` defaults to the model's custom numeric
    ``rompla_frame_skip`` (or 1).

    Args:
        model: path of an MJCF file, or an ``MjModel``.
        state: the state variables, in order; default: for each scalar joint its position, then
            for each its velocity, named ``<joint>`` and ``<joint>_dot``.
        frame_skip: physics steps per control period.
        noise: process noise (off by default).
        rng: seed or generator for the noise.
        nthread: threads for batched rollouts (default: the machine's cores).
        data: an existing ``MjData`` of ``model`` to step (e.g. an environment's own simulator,
            so that the plant and the environment share one state); default a new one.  It is
            reset when given.

    Raises:
        FileNotFoundError: the model file does not exist.
        ValueError: malformed MJCF, a joint that is missing or not scalar, no actuator, or an
            actuator without a control range.
    """

    def __init__(
        self,
        model: str | os.PathLike | mujoco.MjModel,
        *,
        state: Sequence[StateVariable] | None = None,
        frame_skip: int | None = None,
        noise: ProcessNoise | None = None,
        rng: np.random.Generator | int | None = None,
        nthread: int | None = None,
        data: mujoco.MjData | None = None,
    ) -> None:
        self.model = _load_model(model)
        if data is not None and not isinstance(data, mujoco.MjData):
            raise ValueError(f"data must be a mujoco.MjData, got {type(data).__name__}")
        self.data = data if data is not None else mujoco.MjData(self.model)
        m = self.model
        if m.nu == 0:
            raise ValueError("MJCF model has no actuator: a plant needs at least one action")
        if not np.all(m.actuator_ctrllimited):
            raise ValueError("every actuator needs a ctrlrange: the plant's action bounds")
        self.frame_skip = self._frame_skip(frame_skip)
        self.dt = float(m.opt.timestep * self.frame_skip)
        self.variables = tuple(state) if state is not None else self._default_variables()
        self._address = np.array([self._qpos_or_qvel_address(v) for v in self.variables])
        self._is_pos = np.array([v.kind == "pos" for v in self.variables])
        self.state_names = tuple(v.name for v in self.variables)
        self.periodic, self.state_low, self.state_high = self._state_region()
        self.action_names = tuple(
            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"u{i}" for i in range(m.nu)
        )
        self.action_low = m.actuator_ctrlrange[:, 0].copy()
        self.action_high = m.actuator_ctrlrange[:, 1].copy()
        self._actuated_dofs: np.ndarray | None = None
        self._nthread = nthread or os.cpu_count() or 1
        self._rollout_data = [mujoco.MjData(m) for _ in range(self._nthread)]
        self._reset_state: np.ndarray | None = None  # mjSTATE_FULLPHYSICS after a reset
        self._init_noise(noise, rng)
        mujoco.mj_resetData(m, self.data)
        mujoco.mj_forward(m, self.data)

    # -- construction helpers ------------------------------------------------------------------
    def _frame_skip(self, frame_skip: int | None) -> int:
        if frame_skip is None:
            try:
                frame_skip = int(self.model.numeric("rompla_frame_skip").data[0])
            except KeyError:
                frame_skip = 1
        if int(frame_skip) != frame_skip or frame_skip < 1:
            raise ValueError(f"frame_skip must be a positive integer, got {frame_skip!r}")
        return int(frame_skip)

    def _scalar_joints(self) -> list[int]:
        return [j for j in range(self.model.njnt) if int(self.model.jnt_type[j]) in _SCALAR_JOINTS]

    def _default_variables(self) -> tuple[StateVariable, ...]:
        m = self.model
        not_scalar = [
            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint {j}"
            for j in range(m.njnt)
            if int(m.jnt_type[j]) not in _SCALAR_JOINTS
        ]
        if not_scalar:
            # Leaving them out would hide part of the system's state from the learner.
            raise ValueError(
                f"joints {not_scalar} are free or ball joints, whose state is not one position "
                "and one velocity; pass state=[StateVariable(...), ...] to choose the state"
            )
        names = [
            mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_JOINT, j)
            for j in self._scalar_joints()
        ]
        if None in names:
            raise ValueError("every scalar joint must be named to build the default state")
        return tuple(StateVariable(n, n, "pos") for n in names) + tuple(
            StateVariable(f"{n}_dot", n, "vel") for n in names
        )

    def joint_id(self, joint: str) -> int:
        """The MuJoCo id of the scalar joint named ``joint``; ValueError if there is none."""
        jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        if jid < 0:
            raise ValueError(f"MJCF model has no joint named {joint!r}")
        if int(self.model.jnt_type[jid]) not in _SCALAR_JOINTS:
            raise ValueError(
                f"joint {joint!r} is not a hinge or slide joint; only those are states"
            )
        return jid

    def _qpos_or_qvel_address(self, var: StateVariable) -> int:
        jid = self.joint_id(var.joint)
        return int(self.model.jnt_qposadr[jid] if var.kind == "pos" else self.model.jnt_dofadr[jid])

    def _state_region(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m, n = self.model, len(self.variables)
        periodic, low, high = np.zeros(n, bool), np.full(n, -np.inf), np.full(n, np.inf)
        for i, var in enumerate(self.variables):
            if var.kind != "pos":
                continue
            jid = self.joint_id(var.joint)
            if m.jnt_limited[jid]:
                low[i], high[i] = m.jnt_range[jid]
            elif int(m.jnt_type[jid]) == _HINGE:
                periodic[i], low[i], high[i] = True, -np.pi, np.pi
        return periodic, low, high

    def set_noise(self, noise: ProcessNoise | None) -> None:
        super().set_noise(noise)
        if self.noise.forced and self._actuated_dofs is None:
            self._actuated_dofs = self._actuated_dof_moments()

    def _actuated_dof_moments(self) -> np.ndarray:
        """(nu, nv) map from actuator-space disturbance to generalised force (joint actuators)."""
        m = self.model
        moment = np.zeros((m.nu, m.nv))
        for a in range(m.nu):
            if int(m.actuator_trntype[a]) not in _JOINT_TRANSMISSIONS:
                raise ValueError(
                    "force noise needs joint-transmission actuators; actuator "
                    f"{self.action_names[a]!r} drives a tendon, site or body"
                )
            moment[a, m.jnt_dofadr[m.actuator_trnid[a, 0]]] = m.actuator_gear[a, 0]
        return moment

    # -- state access ----------------------------------------------------------------------------
    def _default_state(self) -> np.ndarray:
        data = mujoco.MjData(self.model)
        return self.state_from(data.qpos, data.qvel)

    def state_from(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """State vectors (..., nx) from ``qpos`` (..., nq) and ``qvel`` (..., nv), e.g. of an
        environment's own simulator."""
        out = np.empty((*qpos.shape[:-1], self.state_dim))
        out[..., self._is_pos] = qpos[..., self._address[self._is_pos]]
        out[..., ~self._is_pos] = qvel[..., self._address[~self._is_pos]]
        return self.wrap(out)

    def _get_state(self) -> np.ndarray:
        return self.state_from(self.data.qpos, self.data.qvel)

    def _set_state(self, state: np.ndarray) -> None:
        self.data.qpos[self._address[self._is_pos]] = state[self._is_pos]
        self.data.qvel[self._address[~self._is_pos]] = state[~self._is_pos]
        self.data.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def scene(self, states: np.ndarray) -> Scene:
        """The model's drawable geoms posed at each of ``states`` (T, nx) by MuJoCo's
        kinematics (joints outside the state at their reference positions)."""
        states = self.check_states(states, what="states").reshape(-1, self.state_dim)
        m = self.model
        data = mujoco.MjData(m)
        geoms = [g for g in range(m.ngeom) if int(m.geom_type[g]) in _DRAWN]
        positions = np.empty((len(states), len(geoms), 3))
        rotations = np.empty((len(states), len(geoms), 3, 3))
        for t, state in enumerate(states):
            data.qpos[self._address[self._is_pos]] = state[self._is_pos]
            mujoco.mj_kinematics(m, data)
            positions[t] = data.geom_xpos[geoms]
            rotations[t] = data.geom_xmat[geoms].reshape(-1, 3, 3)
        return Scene(
            names=tuple(
                mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}" for g in geoms
            ),
            kinds=tuple(_DRAWN[int(m.geom_type[g])] for g in geoms),
            sizes=m.geom_size[geoms].copy(),
            rgba=m.geom_rgba[geoms].copy(),
            positions=positions,
            rotations=rotations,
        )

    def _advance(self, action: np.ndarray, disturbance: np.ndarray | None) -> None:
        self.data.ctrl[:] = action
        self.data.qfrc_applied[:] = (
            0.0 if disturbance is None else disturbance @ self._actuated_dofs
        )
        for _ in range(self.frame_skip):
            mujoco.mj_step(self.model, self.data)
        self.data.qfrc_applied[:] = 0.0

    def _full_states(self, starts: np.ndarray) -> np.ndarray:
        """Full-physics state vectors (time, qpos, qvel, act...) for rollouts from ``starts``
        (N, nx): the reset state with the state variables' joints set."""
        if self._reset_state is None:
            data = self._rollout_data[0]
            mujoco.mj_resetData(self.model, data)
            self._reset_state = np.empty(mujoco.mj_stateSize(self.model, _FULL))
            mujoco.mj_getState(self.model, data, self._reset_state, _FULL)
        full = np.repeat(self._reset_state[None], starts.shape[0], axis=0)
        nq = self.model.nq
        full[:, 1 + self._address[self._is_pos]] = starts[:, self._is_pos]
        full[:, 1 + nq + self._address[~self._is_pos]] = starts[:, ~self._is_pos]
        return full

    def _rollout(self, starts: np.ndarray, controls: np.ndarray) -> np.ndarray:
        m = self.model
        initial = self._full_states(self.wrap(starts))
        physics_controls = np.repeat(controls, self.frame_skip, axis=1)
        full, _ = mj_rollout.rollout(m, self._rollout_data, initial, physics_controls)
        full = full[:, self.frame_skip - 1 :: self.frame_skip]
        qpos, qvel = full[..., 1 : 1 + m.nq], full[..., 1 + m.nq : 1 + m.nq + m.nv]
        out = np.empty((starts.shape[0], controls.shape[1] + 1, self.state_dim))
        out[:, 0] = self.wrap(starts)
        out[:, 1:] = self.state_from(qpos, qvel)
        return out, np.ones(out.shape[:2], bool)


def model_path(name: str) -> Path:
    """Path of a model shipped with rompla, e.g. ``model_path("cartpole.xml")``.

    Installed wheels carry ``models/`` inside the package; a source checkout has it at the top.
    """
    candidates = [
        Path(str(resources.files("rompla") / "models" / name)),
        Path(__file__).resolve().parents[2] / "models" / name,
    ]
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(f"model {name!r} not found; looked in {[str(c) for c in candidates]}")
