"""Model structure read from an MJCF plant: the facts about its dynamics the model need not learn.

Four facts are derived, each from what the MJCF says (:func:`derive_structure`):

1. **Positions are integrals of velocities.**  For every hinge and slide joint whose position
   and velocity are both state variables, ``q' = q + dt (v + v') / 2``: MuJoCo integrates the
   joint's position from its velocity, so only the velocity's rate is learned.
2. **A slide's position does not change the accelerations** when nothing in the model depends
   on it: no joint stiffness, no position-dependent actuator (``biasprm[1] = 0``), no tendon or
   equality constraint, no joint before it in its chain (it translates its whole subtree), and
   no contact its subtree's geoms can make (``contype``/``conaffinity``).  Leaving the rail's
   range is the plant's invalid region, not dynamics; gravity along the slide is constant.
3. **A slide's velocity does not change the accelerations** when, in addition, its damping
   force over the task's velocity range plus its friction loss is below 1e-3 of the force
   its actuators can exert (an approximation, stated as such: the friction is negligible),
   and no actuator's force depends on the velocity (``biasprm[2] = 0``).  No other joint's
   equations involve a slide's velocity: Coriolis and centrifugal terms come from rotation.
4. **An unlimited hinge's angle acts through its sine and cosine** when nothing in the model
   depends on the angle itself: no joint stiffness, no position-dependent actuator, no tendon
   or equality constraint.  The angle then enters the dynamics only through its body's
   rotation, so the model may see it as ``(sin, cos)`` (``ModelStructure.circular``):
   continuous where the angle wraps, and with gravity's torque linear in the features
   (``circular=False`` leaves the angles plain).

Hinge angles are always inputs; plants that are not MJCF models get the plain model.
:func:`hinges_in_series` counts the links of the longest hinged chain.
"""

from __future__ import annotations

import mujoco
import numpy as np

from rompla.learning.model import ModelStructure
from rompla.plants.mujoco_plant import MujocoPlant
from rompla.tasks.task import Task

__all__ = ["NEGLIGIBLE_FORCE", "derive_structure", "hinges_in_series"]

# Friction below this fraction of the actuators' force is taken as none (fact 3).
NEGLIGIBLE_FORCE = 1e-3


def derive_structure(plant: object, task: Task, *, circular: bool = True) -> ModelStructure | None:
    """The structure an MJCF plant's model implies for ``task`` (None: the plain model).

    Args:
        plant: a :class:`~rompla.plants.mujoco_plant.MujocoPlant` (others: None).
        task: its sampling box bounds the joint velocities (fact 3).
        circular: give the hinges of fact 4 to the model as their sine and cosine (False:
            as angles).
    """
    if not isinstance(plant, MujocoPlant):
        return None
    m = plant.model
    by_joint: dict[int, dict[str, str]] = {}
    for var in plant.variables:
        by_joint.setdefault(plant.joint_id(var.joint), {})[var.kind] = var.name
    kinematic = tuple(
        (names["pos"], names["vel"]) for names in by_joint.values() if {"pos", "vel"} <= set(names)
    )
    dropped: set[str] = set()
    for joint, names in by_joint.items():
        if int(m.jnt_type[joint]) != mujoco.mjtJoint.mjJNT_SLIDE:
            continue
        if not _position_free(m, joint):
            continue
        dropped |= {names["pos"]} if "pos" in names else set()
        if "vel" in names and _velocity_free(m, joint, task, names["vel"]):
            dropped.add(names["vel"])
    inputs = tuple(n for n in plant.state_names if n not in dropped)
    angles: tuple[str, ...] = ()
    if circular:
        angles = tuple(
            names["pos"]
            for joint, names in by_joint.items()
            if "pos" in names and names["pos"] in inputs and _rotation_only(m, joint)
        )
    if not kinematic and not angles and len(inputs) == len(plant.state_names):
        return None
    return ModelStructure(
        inputs=None if not dropped else inputs, kinematic=kinematic, circular=angles
    )


def hinges_in_series(plant: object) -> int:
    """The most hinge joints on one path from the world to a body of an MJCF plant (0 for a
    plant that is not MJCF): 1 for a pendulum or a cart-pole, 2 for a double pendulum."""
    if not isinstance(plant, MujocoPlant):
        return 0
    m = plant.model
    hinges = np.zeros(m.nbody, int)
    for body in range(1, m.nbody):  # parents come before their children
        own = m.jnt_type[m.body_jntadr[body] : m.body_jntadr[body] + m.body_jntnum[body]]
        hinges[body] = hinges[m.body_parentid[body]] + int(
            np.sum(own == mujoco.mjtJoint.mjJNT_HINGE)
        )
    return int(hinges.max(initial=0))


def _actuators_on(m: mujoco.MjModel, joint: int) -> np.ndarray:
    on_joint = (m.actuator_trntype == mujoco.mjtTrn.mjTRN_JOINT) & (m.actuator_trnid[:, 0] == joint)
    return np.flatnonzero(on_joint)


def _subtree_geoms(m: mujoco.MjModel, joint: int) -> np.ndarray:
    body = int(m.jnt_bodyid[joint])
    inside = np.zeros(m.nbody, bool)
    for b in range(m.nbody):  # parents come before children in MuJoCo's body order
        inside[b] = b == body or (b > 0 and inside[m.body_parentid[b]])
    return np.flatnonzero(inside[m.geom_bodyid])


def _moves_in_the_world_frame(m: mujoco.MjModel, joint: int) -> bool:
    """The joint is the first of a chain: its axis is fixed in the world, so a slide there
    translates its whole subtree (on a moving link its position would change the inertia)."""
    body = int(m.jnt_bodyid[joint])
    if m.body_jntadr[body] != joint:
        return False
    parent = int(m.body_parentid[body])
    while parent > 0:
        if m.body_jntnum[parent]:
            return False
        parent = int(m.body_parentid[parent])
    return True


def _nothing_on_position(m: mujoco.MjModel, joint: int) -> bool:
    """No spring, tendon, equality or position-dependent actuator acts on the joint's
    position itself (facts 2 and 4)."""
    if m.jnt_stiffness[joint] != 0 or m.ntendon or m.neq:
        return False
    return not np.any(m.actuator_biasprm[_actuators_on(m, joint), 1] != 0)


def _position_free(m: mujoco.MjModel, joint: int) -> bool:
    if not (_moves_in_the_world_frame(m, joint) and _nothing_on_position(m, joint)):
        return False
    if m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT:
        return True
    moving = _subtree_geoms(m, joint)
    for g in moving:
        other = np.arange(m.ngeom)
        collide = (m.geom_contype[g] & m.geom_conaffinity[other]) | (
            m.geom_contype[other] & m.geom_conaffinity[g]
        )
        if np.any(collide[~np.isin(other, moving)] != 0):
            return False
    return True


def _rotation_only(m: mujoco.MjModel, joint: int) -> bool:
    """The joint is an unlimited hinge (a periodic state) whose angle acts through its body's
    rotation alone (fact 4)."""
    if int(m.jnt_type[joint]) != mujoco.mjtJoint.mjJNT_HINGE or m.jnt_limited[joint]:
        return False
    return _nothing_on_position(m, joint)


def _velocity_free(m: mujoco.MjModel, joint: int, task: Task, velocity: str) -> bool:
    actuators = _actuators_on(m, joint)
    if actuators.size == 0 or np.any(m.actuator_biasprm[actuators, 2] != 0):
        return False
    gear = np.abs(m.actuator_gear[actuators, 0])
    force = np.sum(gear * np.max(np.abs(m.actuator_ctrlrange[actuators]), axis=1))
    dof = int(m.jnt_dofadr[joint])
    i = task.state_names.index(velocity)
    speed = max(abs(task.sample_low[i]), abs(task.sample_high[i]))
    resistance = m.dof_damping[dof] * speed + m.dof_frictionloss[dof]
    return bool(resistance < NEGLIGIBLE_FORCE * force)
