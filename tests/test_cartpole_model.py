"""The MJCF cart-pole against the paper's eqs. 5-6."""

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rompla import CartPoleEquations, CartPoleParams, cartpole_rate

# Florian's corrected Barto cart-pole, the paper's ref. [13].
PAPER = CartPoleParams(
    cart_mass=1.0,
    pole_mass=0.1,
    half_length=0.5,
    gravity=9.8,
    cart_friction=0.0005,
    pole_friction=0.000002,
)


def test_mjcf_holds_the_papers_constants(cartpole):
    plant, _ = cartpole
    assert CartPoleParams.from_model(plant.model) == pytest.approx(PAPER)
    pole = plant.model.body("pole")
    # a uniform rod of half-length l: inertia m l^2 / 3 about its centre
    assert pole.inertia[0] == pytest.approx(PAPER.pole_mass * PAPER.half_length**2 / 3, rel=1e-9)
    assert plant.action_low == pytest.approx([-10.0]) and plant.action_high == pytest.approx([10.0])
    assert plant.state_high[plant.index("x")] == pytest.approx(2.4)
    assert plant.model.nu == 1  # the hinge is passive
    assert plant.dt == pytest.approx(0.02)


def test_sign_conventions(cartpole):
    plant, _ = cartpole
    params = CartPoleParams.from_model(plant.model)
    # theta > 0 leans the pole's tip towards +x in MuJoCo's geometry
    plant.reset([0.3, 0.0, 0.0, 0.0])
    tip = plant.data.geom_xpos[plant.model.geom("pole").id]
    assert tip[0] > 0 and tip[2] > 0
    # gravity pulls a leaning pole further over; pushing the cart +x tips it back
    assert cartpole_rate([0.3, 0.0, 0.0, 0.0], 0.0, params)[1] > 0
    rate = cartpole_rate([0.0, 0.0, 0.0, 0.0], 5.0, params)
    assert rate[1] < 0 and rate[2] > 0
    # and MuJoCo agrees after one control period
    state, _ = plant.step([0.0])
    assert state[plant.index("theta_dot")] > 0
    plant.reset([0.0, 0.0, 0.0, 0.0])
    state, _ = plant.step([5.0])
    assert state[plant.index("theta_dot")] < 0 and state[plant.index("x_dot")] > 0


def test_reference_integrator_is_accurate():
    """The fine RK4 oracle used below agrees with an adaptive DOP853 solution.

    Away from x_dot = 0 they agree to 1e-12; the sgn(x_dot) friction jump limits both to ~1e-7
    where the cart stops, still 1000x inside the MuJoCo tolerances below.
    """
    fine = CartPoleEquations(PAPER, dt=0.02, substeps=200)
    rng = np.random.default_rng(7)
    for _ in range(3):
        x = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-3, 3), 0.5, 0.0])
        ours = x.copy()
        for force in rng.uniform(-10, 10, 25):
            sol = solve_ivp(
                lambda _t, y, f=force: cartpole_rate(y, f, PAPER),
                (0, 0.02),
                x,
                method="DOP853",
                rtol=1e-12,
                atol=1e-12,
            )
            x = sol.y[:, -1]
            ours = fine.next_state(ours, force)
        assert np.max(np.abs(ours - x)) < 1e-6


# Tolerance: MuJoCo integrates with RK4 at 5 ms (local error O(h^5)) and treats the 0.0005 N
# Coulomb friction as a soft constraint rather than sgn(x_dot).  Over 200 random 2 s runs the
# measured worst deviations were theta 3.6e-4 rad, theta_dot 8.7e-4 rad/s, x_dot 1.0e-4 m/s,
# x 2.7e-5 m (means ~1e-5); the bounds give a margin of about 5x for the chaotic growth of
# errors on other draws, and remain 100x below what a wrong mass, length or sign produces.
MAX_DEV = np.array([2e-3, 5e-3, 1e-3, 2e-4])
MEAN_DEV = np.array([1e-4, 2e-4, 1e-4, 2e-5])


def test_mujoco_matches_equations_on_random_runs(cartpole):
    plant, _ = cartpole
    rng = np.random.default_rng(2024)
    n, steps, hold = 64, 100, 5  # 2 s of forces held 0.1 s
    starts = np.column_stack(
        [
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(-3, 3, n),
            rng.uniform(-1, 1, n),
            rng.uniform(-0.5, 0.5, n),
        ]
    )
    forces = np.repeat(rng.uniform(-10, 10, (n, steps // hold, 1)), hold, axis=1)
    mj, valid = plant.rollout(starts, forces)

    oracle = CartPoleEquations(CartPoleParams.from_model(plant.model), dt=plant.dt, substeps=200)
    ref = np.empty_like(mj)
    ref[:, 0] = starts
    for t in range(steps):
        ref[:, t + 1] = oracle.next_state(ref[:, t], forces[:, t])

    dev = np.abs(plant.wrap(mj - ref))[valid]  # compare while the cart is on the rail
    assert valid[:, -1].sum() >= n // 3, "too few runs stayed on the rail to compare"
    assert np.all(dev.max(axis=0) < MAX_DEV), dev.max(axis=0)
    assert np.all(dev.mean(axis=0) < MEAN_DEV), dev.mean(axis=0)


def test_a_wrong_model_is_caught_by_the_tolerance(cartpole):
    """The comparison can fail: a 5 % heavier pole exceeds the bounds."""
    plant, _ = cartpole
    params = CartPoleParams.from_model(plant.model)
    wrong = CartPoleEquations(
        CartPoleParams(**{**params.__dict__, "pole_mass": params.pole_mass * 1.05}), dt=plant.dt
    )
    start = np.array([0.5, 0.0, 0.0, 0.0])
    forces = np.full((100, 1), 1.0)
    mj, _ = plant.rollout(start, forces)
    x = start
    for f in forces:
        x = wrong.next_state(x, f)
    assert np.any(np.abs(plant.wrap(mj[0, -1] - x)) > MAX_DEV)


def test_timestep_and_integrator_are_the_models(cartpole):
    plant, _ = cartpole
    assert plant.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert plant.frame_skip * plant.model.opt.timestep == pytest.approx(plant.dt)


def test_compiled_rk4_is_rk4_of_the_vectorised_rate():
    """The planners' compiled kernel computes what classical RK4 over ``cartpole_rate`` does."""
    from rompla.plants.cartpole import rk4_state

    equations = CartPoleEquations(PAPER, dt=0.02, substeps=4)
    rng = np.random.default_rng(7)
    states = rng.uniform([-np.pi, -10, -5, -2.4], [np.pi, 10, 5, 2.4], (300, 4))
    states[:20, 2] = 0.0  # the friction's sign at rest
    forces = rng.uniform(-10, 10, (300, 1))
    x, h = states.copy(), equations.dt / equations.substeps
    for _ in range(equations.substeps):
        k1 = cartpole_rate(x, forces, PAPER)
        k2 = cartpole_rate(x + 0.5 * h * k1, forces, PAPER)
        k3 = cartpole_rate(x + 0.5 * h * k2, forces, PAPER)
        k4 = cartpole_rate(x + h * k3, forces, PAPER)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    ours = equations.next_state(states, forces)
    np.testing.assert_allclose(ours, x, rtol=0, atol=1e-12)
    one = rk4_state(*states[5], forces[5, 0], equations.constants, h, equations.substeps)
    np.testing.assert_array_equal(one, ours[5])
    # leading shapes and force shapes are the caller's
    grid = equations.next_state(states[:6].reshape(2, 3, 4), forces[:6, 0].reshape(2, 3))
    np.testing.assert_array_equal(grid.reshape(6, 4), ours[:6])
    np.testing.assert_array_equal(equations.next_state(states[0], forces[0]), ours[0])
    with pytest.raises(ValueError, match=r"\(\.\.\., 4\)"):
        equations.next_state(states[:, :3], forces)
    # a held force: the first period is next_state's, the second next_state of that
    held = equations.held_states(states, forces, 2)
    np.testing.assert_array_equal(held[0], ours)
    np.testing.assert_array_equal(held[1], equations.next_state(ours, forces))
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        equations.held_states(states[:, :3], forces, 2)
    with pytest.raises(ValueError, match="steps"):
        equations.held_states(states, forces, 0)
