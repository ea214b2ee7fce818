"""MJCF models of cart-poles, pendulums and two-link chains written from their physical parameters.

``cartpole_mjcf()`` with its defaults is the built-in cart-pole (``models/cartpole.xml``): the
same masses, inertias, frictions, limits, integrator and control period.  Every constant goes into
the MJCF, which remains the one place the physics is written: plants read it back from there.
"""

from __future__ import annotations

import numpy as np

__all__ = ["cart_double_pole_mjcf", "cartpole_mjcf", "pendulum_mjcf", "two_link_mjcf"]


def _positive(**values: float) -> None:
    for name, value in values.items():
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be finite and > 0, got {value!r}")


def _non_negative(**values: float) -> None:
    for name, value in values.items():
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be finite and >= 0, got {value!r}")


def cartpole_mjcf(
    *,
    cart_mass: float = 1.0,
    pole_mass: float = 0.1,
    pole_length: float = 1.0,
    cart_friction: float = 0.0005,
    cart_damping: float = 0.0,
    hinge_damping: float = 2e-6,
    force_limit: float = 10.0,
    rail: float = 2.4,
    gravity: float = 9.8,
    timestep: float = 0.005,
    frame_skip: int = 4,
) -> str:
    """A cart-pole: a cart on a rail pushed by a force, a uniform pole on a passive hinge.

    Args:
        cart_mass: kg.
        pole_mass: kg, a uniform rod (inertia ``m L^2 / 12`` about its centre).
        pole_length: m (the paper's ``l`` is half of it).
        cart_friction: Coulomb friction force on the cart, N (``frictionloss``).
        cart_damping: viscous friction on the cart, N s/m.
        hinge_damping: viscous friction on the hinge, N m s.
        force_limit: the motor's force bound, N.
        rail: the rail's half-length, m.
        gravity: m/s^2.
        timestep: the physics step, s (RK4).
        frame_skip: physics steps per control period.

    Returns:
        The MJCF text; ``theta = 0`` is upright.

    Raises:
        ValueError: a parameter that is not finite, or not > 0 (>= 0 for frictions).
    """
    _positive(
        cart_mass=cart_mass,
        pole_mass=pole_mass,
        pole_length=pole_length,
        force_limit=force_limit,
        rail=rail,
        gravity=gravity,
        timestep=timestep,
    )
    _non_negative(
        cart_friction=cart_friction, cart_damping=cart_damping, hinge_damping=hinge_damping
    )
    frame_skip = _frame_skip(frame_skip)
    pole = _rod("pole", "hinge", pole_mass, pole_length, hinge_damping, pos=0.0)
    return f"""<mujoco model="cartpole">
{_header(timestep, gravity, frame_skip)}
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <light name="light" pos="0 0 6"/>
{_cart(cart_mass, rail, friction=cart_friction, damping=cart_damping)}
{pole}
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="force" joint="slider" gear="1" ctrlrange="{-force_limit!r} {force_limit!r}"/>
  </actuator>
</mujoco>
"""


def pendulum_mjcf(
    *,
    mass: float = 1.0,
    length: float = 0.5,
    damping: float = 0.0,
    torque_limit: float = 1.0,
    gravity: float = 9.8,
    timestep: float = 0.005,
    frame_skip: int = 4,
) -> str:
    """A torque-limited pendulum: a uniform rod on an actuated hinge, ``hinge = 0`` upright.

    Args:
        mass: kg, a uniform rod (inertia ``m L^2 / 3`` about the hinge).
        length: m.
        damping: viscous friction on the hinge, N m s.
        torque_limit: the motor's torque bound, N m.
        gravity: m/s^2.
        timestep: the physics step, s (RK4).
        frame_skip: physics steps per control period.

    Raises:
        ValueError: a parameter that is not finite, or not > 0 (>= 0 for the damping).
    """
    _positive(
        mass=mass, length=length, torque_limit=torque_limit, gravity=gravity, timestep=timestep
    )
    _non_negative(damping=damping)
    frame_skip = _frame_skip(frame_skip)
    inertia = mass * length**2 / 12
    return f"""<mujoco model="pendulum">
{_header(timestep, gravity, frame_skip)}
  <worldbody>
    <body name="arm">
      <joint name="hinge" type="hinge" axis="0 1 0" damping="{damping!r}"/>
      <inertial pos="0 0 {length / 2!r}" mass="{mass!r}"
                diaginertia="{inertia!r} {inertia!r} 1e-6"/>
      <geom type="capsule" fromto="0 0 0 0 0 {length!r}" size="0.02" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="torque" joint="hinge" gear="1" ctrlrange="{-torque_limit!r} {torque_limit!r}"/>
  </actuator>
</mujoco>
"""


def two_link_mjcf(
    *,
    masses: tuple[float, float] = (1.0, 1.0),
    lengths: tuple[float, float] = (0.5, 0.5),
    damping: float = 0.01,
    torque_limits: tuple[float | None, float | None] = (2.0, 2.0),
    gravity: float = 9.8,
    timestep: float = 0.005,
    frame_skip: int = 4,
) -> str:
    """Two uniform rods in series on hinges ``shoulder`` and ``elbow``, both 0 straight up.

    A motor drives each joint whose torque limit is given: both for a fully actuated arm, the
    shoulder alone for a pendubot, the elbow alone for an acrobot.

    Args:
        masses: kg, of the upper and the lower link (uniform rods).
        lengths: m.
        damping: viscous friction on each hinge, N m s.
        torque_limits: N m, the shoulder's and the elbow's motor bound; ``None`` for no motor.
        gravity: m/s^2.
        timestep: the physics step, s (RK4).
        frame_skip: physics steps per control period.

    Raises:
        ValueError: a parameter that is not finite or not > 0 (>= 0 for the damping), or no
            motor at all.
    """
    for i, (mass, length) in enumerate(zip(masses, lengths, strict=True), start=1):
        _positive(**{f"masses[{i - 1}]": mass, f"lengths[{i - 1}]": length})
    _positive(gravity=gravity, timestep=timestep)
    _non_negative(damping=damping)
    joints = ("shoulder", "elbow")
    motors = [(j, t) for j, t in zip(joints, torque_limits, strict=True) if t is not None]
    if not motors:
        raise ValueError("torque_limits gives no motor: at least one joint must be driven")
    for joint, limit in motors:
        _positive(**{f"{joint} torque limit": limit})
    frame_skip = _frame_skip(frame_skip)
    upper = _rod("upper", "shoulder", masses[0], lengths[0], damping, pos=0.0)
    lower = _rod("lower", "elbow", masses[1], lengths[1], damping, pos=lengths[0])
    return f"""<mujoco model="two-link">
{_header(timestep, gravity, frame_skip)}
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <light name="light" pos="0 0 6"/>
{upper}
{lower}
      </body>
    </body>
  </worldbody>
  <actuator>
{_motors(motors)}
  </actuator>
</mujoco>
"""


def cart_double_pole_mjcf(
    *,
    cart_mass: float = 1.0,
    pole_masses: tuple[float, float] = (0.1, 0.1),
    pole_lengths: tuple[float, float] = (0.6, 0.6),
    cart_damping: float = 0.0,
    hinge_damping: float = 2e-6,
    force_limit: float = 20.0,
    rail: float = 2.4,
    gravity: float = 9.8,
    timestep: float = 0.005,
    frame_skip: int = 4,
) -> str:
    """A cart on a rail, pushed by a force, carrying two uniform poles in series on passive
    hinges ``hinge_1`` and ``hinge_2`` (both 0 upright).

    Args:
        cart_mass: kg.
        pole_masses: kg, of the lower and the upper pole (uniform rods).
        pole_lengths: m.
        cart_damping: viscous friction on the cart, N s/m.
        hinge_damping: viscous friction on each hinge, N m s.
        force_limit: the motor's force bound, N.
        rail: the rail's half-length, m.
        gravity: m/s^2.
        timestep: the physics step, s (RK4).
        frame_skip: physics steps per control period.

    Raises:
        ValueError: a parameter that is not finite, or not > 0 (>= 0 for the frictions).
    """
    for i, (mass, length) in enumerate(zip(pole_masses, pole_lengths, strict=True)):
        _positive(**{f"pole_masses[{i}]": mass, f"pole_lengths[{i}]": length})
    _positive(
        cart_mass=cart_mass, force_limit=force_limit, rail=rail, gravity=gravity, timestep=timestep
    )
    _non_negative(cart_damping=cart_damping, hinge_damping=hinge_damping)
    frame_skip = _frame_skip(frame_skip)
    first = _rod("pole_1", "hinge_1", pole_masses[0], pole_lengths[0], hinge_damping, pos=0.0)
    second = _rod(
        "pole_2", "hinge_2", pole_masses[1], pole_lengths[1], hinge_damping, pos=pole_lengths[0]
    )
    return f"""<mujoco model="cart-double-pole">
{_header(timestep, gravity, frame_skip)}
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <light name="light" pos="0 0 6"/>
{_cart(cart_mass, rail, friction=0.0, damping=cart_damping)}
{first}
{second}
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
{_motors([("slider", force_limit)])}
  </actuator>
</mujoco>
"""


def _cart(mass: float, rail: float, *, friction: float, damping: float) -> str:
    """The rail (a thin capsule) and an open ``<body>`` of the cart on its slide ``slider``,
    limited to the rail, with Coulomb ``friction`` and viscous ``damping``."""
    ends = f"{-rail!r} 0 0  {rail!r} 0 0"
    return f"""    <geom name="rail" type="capsule" fromto="{ends}" size="0.02"/>
    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" range="{-rail!r} {rail!r}"
             frictionloss="{friction!r}" damping="{damping!r}"/>
      <inertial pos="0 0 0" mass="{mass!r}" diaginertia="0.01 0.01 0.01"/>
      <geom name="cart" type="box" size="0.2 0.15 0.1"/>"""


def _rod(body: str, joint: str, mass: float, length: float, damping: float, *, pos: float) -> str:
    """An open ``<body>`` at height ``pos`` in its parent: a uniform rod of ``mass`` and
    ``length`` pointing up from a hinge about y (inertia ``m L^2 / 12`` about its centre)."""
    half, inertia = length / 2, mass * length**2 / 12
    return f"""    <body name="{body}" pos="0 0 {pos!r}">
      <joint name="{joint}" type="hinge" axis="0 1 0" damping="{damping!r}"/>
      <inertial pos="0 0 {half!r}" mass="{mass!r}" diaginertia="{inertia!r} {inertia!r} 1e-6"/>
      <geom name="{body}" type="capsule" fromto="0 0 0  0 0 {length!r}" size="0.02"/>"""


def _motors(motors: list[tuple[str, float]]) -> str:
    return "\n".join(
        f'    <motor name="{joint}_motor" joint="{joint}" gear="1" '
        f'ctrlrange="{-limit!r} {limit!r}"/>'
        for joint, limit in motors
    )


def _header(timestep: float, gravity: float, frame_skip: int) -> str:
    """Compiler, RK4 at ``timestep``, gravity, no contacts, and the control period."""
    return f"""  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="{timestep!r}" integrator="RK4" gravity="0 0 {-gravity!r}">
    <flag contact="disable"/>
  </option>
  <custom>
    <numeric name="rompla_frame_skip" data="{frame_skip}"/>
  </custom>"""


def _frame_skip(frame_skip: int) -> int:
    if int(frame_skip) != frame_skip or frame_skip < 1:
        raise ValueError(f"frame_skip must be an integer >= 1, got {frame_skip!r}")
    return int(frame_skip)
