"""The cart-pole's equations of motion (paper eqs. 5-6), as a reference and a "true model".

State order is the paper's, ``(theta, theta_dot, x_dot, x)``, with ``theta = 0`` upright and a
positive ``theta`` leaning the pole towards ``+x``.  The parameters are read from the MJCF model, so
that the MuJoCo plant and these equations describe one system written down once.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

__all__ = ["STATE_NAMES", "CartPoleEquations", "CartPoleParams", "cartpole_rate"]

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

    def rate(self, states: np.ndarray, forces: np.ndarray) -> np.ndarray:
        """Eqs. 5-6; shapes as :func:`cartpole_rate`."""
        return cartpole_rate(states, forces, self.params)

    def next_state(self, states: np.ndarray, forces: np.ndarray) -> np.ndarray:
        """States one control period later under constant ``forces``; shape (..., 4).

        The angle is not wrapped here: callers that compare angles wrap them.
        """
        x = np.asarray(states, dtype=float)
        h = self.dt / self.substeps
        for _ in range(self.substeps):
            k1 = self.rate(x, forces)
            k2 = self.rate(x + 0.5 * h * k1, forces)
            k3 = self.rate(x + 0.5 * h * k2, forces)
            k4 = self.rate(x + h * k3, forces)
            x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        return x
