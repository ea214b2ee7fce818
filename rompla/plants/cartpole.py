"""The cart-pole: its equations of motion (paper eqs. 5-6), as a reference and a "true model",
and the MJCF cart-pole plant with the paper's state order.

State order is the paper's, ``(theta, theta_dot, x_dot, x)``, with ``theta = 0`` upright and a
positive ``theta`` leaning the pole towards ``+x``.  The parameters are read from the MJCF model, so
that the MuJoCo plant and these equations describe one system written down once.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numba import njit

from rompla.plants.base import ProcessNoise
from rompla.plants.mujoco_plant import MujocoPlant, StateVariable, model_path

__all__ = [
    "CARTPOLE_STATE",
    "STATE_NAMES",
    "CartPoleEquations",
    "CartPoleParams",
    "cartpole_plant",
    "cartpole_rate",
]

STATE_NAMES = ("theta", "theta_dot", "x_dot", "x")


@dataclass(frozen=True)
class CartPoleParams:
    """Physical constants of eqs. 5-6 (SI units).

    Attributes:
        cart_mass: m_c, kg.
        pole_mass: m_p, kg.
        half_length: l, distance from the hinge to the pole's centre of mass, m.
        gravity: g, m/s^2.
        cart_friction: mu_c, Coulomb friction force on the cart, N.
        pole_friction: mu_p, viscous friction coefficient of the hinge, N m s.
    """

    cart_mass: float
    pole_mass: float
    half_length: float
    gravity: float
    cart_friction: float
    pole_friction: float

    @classmethod
    def from_model(
        cls,
        model: mujoco.MjModel,
        *,
        cart: str = "cart",
        pole: str = "pole",
        slider: str = "slider",
        hinge: str = "hinge",
    ) -> CartPoleParams:
        """Read the constants back from an ``MjModel`` built like ``models/cartpole.xml``."""

        def body(name: str) -> int:
            return model.body(name).id

        def dof(name: str) -> int:
            return int(model.jnt_dofadr[model.joint(name).id])

        return cls(
            cart_mass=float(model.body_mass[body(cart)]),
            pole_mass=float(model.body_mass[body(pole)]),
            half_length=float(np.linalg.norm(model.body_ipos[body(pole)])),
            gravity=float(-model.opt.gravity[2]),
            cart_friction=float(model.dof_frictionloss[dof(slider)]),
            pole_friction=float(model.dof_damping[dof(hinge)]),
        )


def cartpole_rate(states: np.ndarray, forces: np.ndarray, params: CartPoleParams) -> np.ndarray:
    """State rates of eqs. 5-6.

    Args:
        states: shape (..., 4), ``(theta, theta_dot, x_dot, x)``.
        forces: shape (...,) or (..., 1), the force F on the cart, N.
        params: the physical constants.

    Returns:
        Shape (..., 4): ``(theta_dot, theta_ddot, x_ddot, x_dot)``.
    """
    states = np.asarray(states, dtype=float)
    force = np.asarray(forces, dtype=float)
    if force.ndim == states.ndim:
        force = force[..., 0]
    theta, theta_dot, x_dot = states[..., 0], states[..., 1], states[..., 2]
    p = params
    total = p.cart_mass + p.pole_mass
    sin, cos = np.sin(theta), np.cos(theta)
    friction = p.cart_friction * np.sign(x_dot)
    theta_ddot = (
        p.gravity * sin
        + cos * (-force - p.pole_mass * p.half_length * theta_dot**2 * sin + friction) / total
        - p.pole_friction * theta_dot / (p.pole_mass * p.half_length)
    ) / (p.half_length * (4.0 / 3.0 - p.pole_mass * cos**2 / total))
    x_ddot = (
        force + p.pole_mass * p.half_length * (theta_dot**2 * sin - theta_ddot * cos) - friction
    ) / total
    return np.stack([theta_dot, theta_ddot, x_ddot, x_dot], axis=-1)


class CartPoleEquations:
    """Eqs. 5-6 integrated by classical RK4: the cart-pole's true model.

    Args:
        params: physical constants (e.g. ``CartPoleParams.from_model(plant.model)``).
        dt: control period, s.
        substeps: RK4 steps per control period.
    """

    state_names = STATE_NAMES

    def __init__(self, params: CartPoleParams, *, dt: float, substeps: int = 4) -> None:
        if dt <= 0 or substeps < 1:
            raise ValueError(f"need dt > 0 and substeps >= 1, got dt={dt}, substeps={substeps}")
        self.params = params
        self.dt = float(dt)
        self.substeps = int(substeps)
        #: The constants in the order the compiled kernels take them, shape (6,).
        self.constants = np.array(
            [
                params.cart_mass,
                params.pole_mass,
                params.half_length,
                params.gravity,
                params.cart_friction,
                params.pole_friction,
            ]
        )

    def next_state(self, states: np.ndarray, forces: np.ndarray) -> np.ndarray:
        """States one control period later under constant ``forces``; shape (..., 4).

        Args:
            states: shape (..., 4).
            forces: shape (...,) or (..., 1), broadcast against the states' leading shape.

        The angle is not wrapped here: callers that compare angles wrap them.
        """
        x = np.asarray(states, dtype=float)
        if x.shape[-1:] != (4,):
            raise ValueError(f"states must have shape (..., 4), got {x.shape}")
        force = np.asarray(forces, dtype=float)
        if force.ndim == x.ndim and force.ndim > 0:
            force = force[..., 0]
        if force.shape != x.shape[:-1]:
            force = np.broadcast_to(force, x.shape[:-1])
        out = rk4_held(
            x.reshape(-1, 4),
            force.reshape(-1),
            self.constants,
            self.dt / self.substeps,
            self.substeps,
            1,
        )
        return out.reshape(x.shape)

    def held_states(self, states: np.ndarray, forces: np.ndarray, steps: int) -> np.ndarray:
        """The states after each of ``steps`` control periods with the forces held.

        Args:
            states: shape (N, 4).
            forces: shape (N,) or (N, 1).
            steps: control periods, >= 1.

        Returns:
            Shape (steps, N, 4), as ``steps`` calls of :meth:`next_state`; angles not wrapped.
        """
        x = np.asarray(states, dtype=float)
        force = np.asarray(forces, dtype=float).reshape(-1)
        if x.ndim != 2 or x.shape[1] != 4 or force.shape != (x.shape[0],):
            raise ValueError(
                f"need states (N, 4) and forces (N,), got {x.shape} and {np.shape(forces)}"
            )
        if int(steps) != steps or steps < 1:
            raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
        return rk4_held(x, force, self.constants, self.dt / self.substeps, self.substeps, steps)


# The planners propagate thousands of short branches per second through these equations; numpy's
# per-call overhead on (N, 4) arrays cost more than the arithmetic, so the RK4 loop is compiled.
# It computes exactly what `cartpole_rate` does (tests hold the two to 1e-12).


@njit(cache=True, inline="always")
def _rate(theta, theta_dot, x_dot, force, k):
    """``(theta_ddot, x_ddot)`` of eqs. 5-6 from the derived constants ``k`` of ``_derived``."""
    gravity, cart_friction, inv_total, pole_ml, viscous, inertia, pole_ratio = k
    sin, cos = np.sin(theta), np.cos(theta)
    friction = cart_friction if x_dot > 0.0 else (-cart_friction if x_dot < 0.0 else 0.0)
    theta_ddot = (
        gravity * sin
        + cos * (-force - pole_ml * theta_dot * theta_dot * sin + friction) * inv_total
        - viscous * theta_dot
    ) / (inertia - pole_ratio * cos * cos)
    x_ddot = (
        force + pole_ml * (theta_dot * theta_dot * sin - theta_ddot * cos) - friction
    ) * inv_total
    return theta_ddot, x_ddot


@njit(cache=True, inline="always")
def _derived(c):
    cart_mass, pole_mass, half_length, gravity, cart_friction, pole_friction = (
        c[0],
        c[1],
        c[2],
        c[3],
        c[4],
        c[5],
    )
    total = cart_mass + pole_mass
    return (
        gravity,
        cart_friction,
        1.0 / total,
        pole_mass * half_length,
        pole_friction / (pole_mass * half_length),
        half_length * 4.0 / 3.0,
        half_length * pole_mass / total,
    )


@njit(cache=True, inline="always")
def _rk4(theta, theta_dot, x_dot, x, force, k, h, substeps):
    for _ in range(substeps):
        a1, b1 = _rate(theta, theta_dot, x_dot, force, k)
        th2, thd2, xd2 = theta + 0.5 * h * theta_dot, theta_dot + 0.5 * h * a1, x_dot + 0.5 * h * b1
        a2, b2 = _rate(th2, thd2, xd2, force, k)
        th3, thd3, xd3 = theta + 0.5 * h * thd2, theta_dot + 0.5 * h * a2, x_dot + 0.5 * h * b2
        a3, b3 = _rate(th3, thd3, xd3, force, k)
        th4, thd4, xd4 = theta + h * thd3, theta_dot + h * a3, x_dot + h * b3
        a4, b4 = _rate(th4, thd4, xd4, force, k)
        theta, theta_dot, x_dot, x = (
            theta + h / 6.0 * (theta_dot + 2.0 * thd2 + 2.0 * thd3 + thd4),
            theta_dot + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
            x_dot + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4),
            x + h / 6.0 * (x_dot + 2.0 * xd2 + 2.0 * xd3 + xd4),
        )
    return theta, theta_dot, x_dot, x


@njit(cache=True)
def rk4_state(theta, theta_dot, x_dot, x, force, c, h, substeps):
    """One state ``substeps`` RK4 steps of ``h`` seconds on; ``c`` as
    :attr:`CartPoleEquations.constants`.  Returns the 4 floats."""
    return _rk4(theta, theta_dot, x_dot, x, force, _derived(c), h, substeps)


@njit(cache=True)
def rk4_held(states, forces, c, h, substeps, steps):
    """``rk4_state`` over states (N, 4) and forces (N,), ``steps`` control periods with the
    forces held; returns (steps, N, 4)."""
    k = _derived(c)
    out = np.empty((steps, states.shape[0], 4))
    for i in range(states.shape[0]):
        th, thd, xd, x = states[i, 0], states[i, 1], states[i, 2], states[i, 3]
        for t in range(steps):
            th, thd, xd, x = _rk4(th, thd, xd, x, forces[i], k, h, substeps)
            out[t, i, 0], out[t, i, 1], out[t, i, 2], out[t, i, 3] = th, thd, xd, x
    return out


CARTPOLE_STATE = (
    StateVariable("theta", "hinge", "pos"),
    StateVariable("theta_dot", "hinge", "vel"),
    StateVariable("x_dot", "slider", "vel"),
    StateVariable("x", "slider", "pos"),
)


def cartpole_plant(
    *, noise: ProcessNoise | None = None, rng: np.random.Generator | int | None = None
) -> MujocoPlant:
    """The MJCF cart-pole with the paper's state order ``(theta, theta_dot, x_dot, x)``."""
    return MujocoPlant(model_path("cartpole.xml"), state=CARTPOLE_STATE, noise=noise, rng=rng)
