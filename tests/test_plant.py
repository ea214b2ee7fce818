"""The plant interface, on the cart-pole, the mountain car and small inline MJCF models."""

import mujoco
import numpy as np
import pytest

import rompla
from rompla import MujocoPlant, Plant, ProcessNoise, StateVariable

ARM_XML = """
<mujoco model="arm">
  <compiler angle="radian"/>
  <option timestep="0.01"/>
  <worldbody>
    <body name="upper">
      <joint name="shoulder" type="hinge" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.5" size="0.03" mass="1"/>
      <body name="lower" pos="0 0 -0.5">
        <joint name="elbow" type="hinge" axis="0 1 0" range="-2 2"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.5" size="0.03" mass="0.5"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" ctrlrange="-2 2"/>
    <motor name="elbow_motor" joint="elbow" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""


@pytest.fixture
def arm(tmp_path):
    path = tmp_path / "arm.xml"
    path.write_text(ARM_XML)
    return MujocoPlant(path, frame_skip=2)


def _random_valid_states(plant, rng, n):
    """States drawn uniformly in the valid region, unbounded dimensions within +-3."""
    low = np.where(np.isfinite(plant.state_low), plant.state_low, -3.0)
    high = np.where(np.isfinite(plant.state_high), plant.state_high, 3.0)
    states = rng.uniform(low, high, (n, plant.state_dim))
    return plant.wrap(states)


def _assert_wrapped(plant, states):
    angles = np.asarray(states)[..., plant.periodic]
    assert np.all((angles >= -np.pi) & (angles < np.pi)), angles


@pytest.mark.parametrize(
    ("name", "escape", "push", "leaves"),
    [
        pytest.param("cartpole", [0.0, 0.0, 2.0, 2.35], [10.0], True, id="cartpole"),
        pytest.param("mountain_car", [0.59, 0.07], [1.0], False, id="mountain_car"),
        pytest.param("arm", [0.0, 1.9, 0.0, 20.0], [0.0, 1.0], True, id="arm"),
    ],
)
def test_plants_satisfy_the_protocol(name, escape, push, leaves, request, rng):
    fixture = request.getfixturevalue(name)
    plant = fixture if name == "arm" else fixture[0]
    assert isinstance(plant, Plant)
    nx, nu = plant.state_dim, plant.action_dim
    # names, shapes and bounds
    assert nx == len(plant.state_names) >= 1 and nu == len(plant.action_names) >= 1
    assert all(isinstance(n, str) for n in plant.state_names + plant.action_names)
    assert plant.periodic.shape == (nx,) and plant.periodic.dtype == bool
    for bound in (plant.state_low, plant.state_high):
        assert bound.shape == (nx,) and not np.any(np.isnan(bound))
    assert np.all(plant.state_low < plant.state_high)
    for bound in (plant.action_low, plant.action_high):
        assert bound.shape == (nu,) and np.all(np.isfinite(bound))
    assert np.all(plant.action_low < plant.action_high)
    assert np.isfinite(plant.dt) and plant.dt > 0

    # reset(state) returns that state, its angles wrapped, and makes it the plant's state
    starts = _random_valid_states(plant, rng, 6)
    for start in starts:
        shifted = start + 2 * np.pi * plant.periodic  # one turn further: the same state
        state = plant.reset(shifted)
        assert state.shape == (nx,)
        np.testing.assert_allclose(state, start, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(plant.state, state)

    # step returns the next state (nx,), wrapped, and whether it is valid; from ``escape`` the
    # push leaves the valid region (the rail's end, the elbow's soft limit) or, for the mountain
    # car whose road ends in a wall, cannot
    flags = []
    for start, pushes in (
        (starts[0], rng.uniform(plant.action_low, plant.action_high, (20, nu))),
        (np.asarray(escape, float), np.tile(push, (20, 1))),
    ):
        plant.reset(start)
        for action in pushes:
            state, valid = plant.step(action)
            assert state.shape == (nx,) and isinstance(valid, bool)
            _assert_wrapped(plant, state)
            np.testing.assert_array_equal(plant.state, state)
            assert valid == bool(plant.is_valid(state))
            flags.append(valid)
    assert (not all(flags[20:])) == leaves

    # rollout: (N, T+1, nx) trajectories from the starts, validity (N, T+1) that never returns
    actions = rng.uniform(plant.action_low, plant.action_high, (len(starts), 15, nu))
    trajectories, valid = plant.rollout(starts, actions)
    assert trajectories.shape == (len(starts), 16, nx) and valid.shape == (len(starts), 16)
    assert valid.dtype == bool
    np.testing.assert_allclose(trajectories[:, 0], starts, rtol=0, atol=1e-12)
    _assert_wrapped(plant, trajectories)
    inside = np.all((trajectories >= plant.state_low) & (trajectories <= plant.state_high), axis=-1)
    np.testing.assert_array_equal(valid, np.logical_and.accumulate(inside, axis=1))

    # is_valid is membership of [state_low, state_high], batched over leading dimensions
    np.testing.assert_array_equal(plant.is_valid(starts), np.ones(len(starts), bool))
    assert plant.is_valid(starts.reshape(2, 3, nx)).shape == (2, 3)
    for i in range(nx):
        for bound, outward in ((plant.state_low, -1.0), (plant.state_high, 1.0)):
            probe = starts[0].copy()
            if np.isfinite(bound[i]):
                probe[i] = bound[i]
                assert plant.is_valid(probe), (i, "edge")
                probe[i] = bound[i] + outward * 1e-6
                assert not plant.is_valid(probe), (i, "outside")
            else:
                probe[i] = outward * 1e9
                assert plant.is_valid(probe), (i, "unbounded")


def test_any_mjcf_model_reads_names_limits_and_period(arm):
    assert arm.state_names == ("shoulder", "elbow", "shoulder_dot", "elbow_dot")
    assert arm.action_names == ("u0", "elbow_motor")
    np.testing.assert_array_equal(arm.periodic, [True, False, False, False])
    np.testing.assert_array_equal(arm.state_low[:2], [-np.pi, -2.0])
    np.testing.assert_array_equal(arm.action_high, [2.0, 1.0])
    assert arm.dt == pytest.approx(0.02)
    state, valid = arm.step([1.0, -1.0])
    assert state.shape == (4,) and valid


def test_cartpole_state_is_in_the_papers_order(cartpole):
    plant, task = cartpole
    assert plant.state_names == ("theta", "theta_dot", "x_dot", "x")
    state = plant.reset(task.start)
    np.testing.assert_array_equal(state, [-np.pi, 0.0, 0.0, 2.0])
    assert plant.data.qpos[0] == 2.0 and plant.data.qpos[1] == -np.pi  # slider, hinge


@pytest.mark.parametrize("name", ["cartpole-swingup", "mountain-car"])
def test_batched_rollout_equals_stepping(name, rng):
    plant, task = rompla.make(name)
    n, steps = 5, 40
    starts = task.sample(rng, n)
    starts[:, ~np.isfinite(plant.state_low)] = 0.0
    actions = rng.uniform(plant.action_low, plant.action_high, (n, steps, plant.action_dim))
    batched, valid = plant.rollout(starts, actions)
    assert batched.shape == (n, steps + 1, plant.state_dim) and valid.shape == (n, steps + 1)
    for i in range(n):
        plant.reset(starts[i])
        stepped = [plant.state] + [plant.step(a)[0] for a in actions[i]]
        np.testing.assert_array_equal(batched[i], np.array(stepped))


def test_rollout_leaves_the_plant_state_alone(cartpole, rng):
    plant, task = cartpole
    plant.reset(task.start)
    plant.step([3.0])
    before = plant.state
    plant.rollout(before, rng.uniform(-10, 10, (10, 1)))
    np.testing.assert_array_equal(plant.state, before)


def test_actions_are_clipped_to_the_actuator_range(cartpole):
    plant, task = cartpole
    plant.reset(task.start)
    a, _ = plant.step([100.0])
    plant.reset(task.start)
    b, _ = plant.step([10.0])
    np.testing.assert_array_equal(a, b)


def test_rail_ends_validity(cartpole):
    plant, _ = cartpole
    plant.reset([0.0, 0.0, 0.0, 2.3])
    valid = True
    for _ in range(100):
        state, valid = plant.step([10.0])
        if not valid:
            break
    assert not valid and state[plant.index("x")] > 2.4
    _, ok = plant.rollout([0.0, 0.0, 0.0, 2.3], np.full((100, 1), 10.0))
    assert ok[0, 0] and not ok[0, -1]
    assert np.all(np.diff(ok[0].astype(int)) <= 0)  # once invalid, stays invalid


def test_angles_are_wrapped(cartpole):
    plant, _ = cartpole
    state = plant.reset([3 * np.pi + 0.1, 0.0, 0.0, 0.0])
    assert state[0] == pytest.approx(-np.pi + 0.1)
    plant.reset([3.1, 20.0, 0.0, 0.0])  # spin through pi
    for _ in range(5):
        state, _ = plant.step([0.0])
        assert -np.pi <= state[0] < np.pi


def test_no_noise_by_default_is_deterministic(cartpole, rng):
    plant, task = cartpole
    actions = rng.uniform(-10, 10, (30, 1))
    runs = []
    for _ in range(2):
        plant.reset(task.start)
        runs.append([plant.step(a)[0] for a in actions])
    np.testing.assert_array_equal(runs[0], runs[1])


def test_force_noise_is_an_added_force_from_the_seeded_generator(cartpole):
    """A noisy step equals a noiseless step with the drawn disturbance added to the force."""
    _, task = cartpole
    sigma, seed = 1.5, 99
    noisy = rompla.make("cartpole-swingup", noise=ProcessNoise(force_std=sigma), rng=seed)[0]
    clean = rompla.cartpole_plant()
    draws = np.random.default_rng(seed).normal(0.0, sigma, 20)
    noisy.reset(task.start)
    clean.reset(task.start)
    for push in draws:
        a, _ = noisy.step([2.0])
        b, _ = clean.step([2.0 + push])
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_force_noise_per_actuator():
    """One std per actuator: equal ones draw what the scalar draws, a zero one disturbs only
    the others, and a wrong count is named."""
    import mujoco

    from rompla.plants.builder import two_link_mjcf

    def plant(std):
        model = mujoco.MjModel.from_xml_string(two_link_mjcf(torque_limits=(5.0, 2.0)))
        return rompla.MujocoPlant(model, noise=ProcessNoise(force_std=std), rng=7)

    def run(p, pushes=None):
        p.reset(np.array([0.3, -0.2, 0.0, 0.0]))
        pushes = np.zeros((20, 2)) if pushes is None else pushes
        return np.array([p.step(u)[0] for u in pushes])

    np.testing.assert_array_equal(run(plant(0.4)), run(plant((0.4, 0.4))))
    draws = np.random.default_rng(7).normal(0.0, [0.4, 0.0], (20, 2))
    np.testing.assert_allclose(run(plant((0.4, 0.0))), run(plant(0.0), draws), atol=1e-12)
    with pytest.raises(ValueError, match="force_std has 3 values for 2 dimensions"):
        plant((0.1, 0.2, 0.3))
    with pytest.raises(ValueError, match="force_std must be finite and >= 0"):
        ProcessNoise(force_std=(0.1, -1.0))


def test_noise_is_reproducible_for_a_seed(cartpole):
    _, task = cartpole

    def run(seed):
        plant, _ = rompla.make("cartpole-swingup", noise=ProcessNoise(force_std=1.0), rng=seed)
        plant.reset(task.start)
        return np.array([plant.step([0.0])[0] for _ in range(20)])

    np.testing.assert_array_equal(run(3), run(3))
    assert np.abs(run(3) - run(4)).max() > 1e-4
    plant, _ = rompla.make("cartpole-swingup", noise=ProcessNoise(force_std=1.0), rng=3)
    plant.reset(task.start, seed=3)
    first = np.array([plant.step([0.0])[0] for _ in range(20)])
    plant.reset(task.start, seed=3)
    np.testing.assert_array_equal(first, [plant.step([0.0])[0] for _ in range(20)])


def test_state_noise_has_the_requested_spread():
    std = np.array([0.01, 0.001])
    plant = rompla.MountainCarPlant(noise=ProcessNoise(state_std=tuple(std)), rng=1)
    clean = rompla.MountainCarPlant()
    start = np.array([-0.5, 0.0])
    clean.reset(start)
    expected, _ = clean.step([0.0])
    samples = []
    for _ in range(2000):
        plant.reset(start)
        samples.append(plant.step([0.0])[0])
    samples = np.array(samples)
    np.testing.assert_allclose(samples.std(axis=0), std, rtol=0.1)
    assert np.all(np.abs(samples.mean(axis=0) - expected) < 4 * std / np.sqrt(2000))


def test_mountain_car_follows_its_equations(mountain_car):
    plant, task = mountain_car
    state = plant.reset(task.start)
    for a in (1.0, -1.0, 0.5):
        v = np.clip(state[1] + 0.0015 * a - 0.0025 * np.cos(3 * state[0]), -0.07, 0.07)
        expected = [state[0] + v, v]
        state, valid = plant.step([a])
        np.testing.assert_allclose(state, expected, rtol=0, atol=1e-15)
        assert valid
    plant.reset([-1.19, -0.05])
    state, _ = plant.step([-1.0])
    np.testing.assert_array_equal(state, [-1.2, 0.0])  # the wall stops the car


def test_a_bang_bang_policy_reaches_the_flag(mountain_car):
    """Oracle: pushing along the velocity pumps energy and reaches the flag within ~120 steps."""
    plant, task = mountain_car
    state, steps = plant.reset(task.start), 0
    while not task.is_goal(state) and steps < 300:
        state, _ = plant.step([1.0 if state[1] >= 0 else -1.0])
        steps += 1
    assert task.is_goal(state) and steps < 200


class TestBadInput:
    def test_wrong_action_shape(self, cartpole):
        plant, _ = cartpole
        with pytest.raises(ValueError, match="trailing dimension 1"):
            plant.step([1.0, 2.0])
        with pytest.raises(ValueError, match="one action"):
            plant.step([[1.0], [2.0]])

    @pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
    def test_non_finite_action(self, cartpole, bad):
        with pytest.raises(ValueError, match="finite"):
            cartpole[0].step([bad])

    def test_wrong_state_shape_and_nan(self, cartpole):
        plant, _ = cartpole
        with pytest.raises(ValueError, match="trailing dimension 4"):
            plant.reset([0.0, 0.0])
        with pytest.raises(ValueError, match="finite"):
            plant.reset([0.0, np.nan, 0.0, 0.0])

    def test_state_outside_the_rail(self, cartpole):
        with pytest.raises(ValueError, match=r"x=3 not in \[-2.4, 2.4\]"):
            cartpole[0].reset([0.0, 0.0, 0.0, 3.0])

    def test_rollout_shapes(self, cartpole):
        plant, task = cartpole
        with pytest.raises(ValueError, match="rollout"):
            plant.rollout(np.zeros((3, 4)), np.zeros((2, 10, 1)))
        with pytest.raises(ValueError, match="finite"):
            plant.rollout(task.start, np.full((5, 1), np.nan))

    def test_missing_model_file(self, tmp_path):
        with pytest.raises(FileNotFoundError, match="not found"):
            MujocoPlant(tmp_path / "nope.xml")

    def test_malformed_mjcf(self, tmp_path):
        path = tmp_path / "broken.xml"
        path.write_text("<mujoco><worldbody><body></mujoco>")
        with pytest.raises(ValueError, match="malformed MJCF"):
            MujocoPlant(path)

    def test_model_without_actuator(self, tmp_path):
        path = tmp_path / "passive.xml"
        path.write_text(ARM_XML.split("<actuator>")[0] + "</mujoco>")
        with pytest.raises(ValueError, match="no actuator"):
            MujocoPlant(path)

    def test_free_joint_needs_an_explicit_state(self):
        # A ball on a free joint beside the arm: its 7 + 6 coordinates are no scalar state.
        xml = ARM_XML.replace(
            "<worldbody>",
            '<worldbody><body name="ball"><freejoint/><geom size="0.1"/></body>',
        )
        model = mujoco.MjModel.from_xml_string(xml)
        with pytest.raises(ValueError, match="free or ball joints"):
            MujocoPlant(model)
        chosen = [StateVariable("elbow", "elbow", "pos"), StateVariable("w", "elbow", "vel")]
        assert MujocoPlant(model, state=chosen).state_dim == 2

    def test_force_noise_needs_joint_actuators(self, arm):
        xml = (
            ARM_XML.replace('<motor joint="shoulder" ctrlrange="-2 2"/>', "")
            .replace(
                "</worldbody>",
                '<site name="tip" pos="0 0 -1"/></worldbody>',
            )
            .replace(
                '<motor name="elbow_motor" joint="elbow" ctrlrange="-1 1"/>',
                '<motor name="push" site="tip" gear="1 0 0 0 0 0" ctrlrange="-1 1"/>',
            )
        )
        plant = MujocoPlant(mujoco.MjModel.from_xml_string(xml))
        with pytest.raises(ValueError, match="'push' drives a tendon, site or body"):
            plant.set_noise(ProcessNoise(force_std=0.1))

    def test_unknown_joint(self, arm):
        with pytest.raises(ValueError, match="no joint named 'wrist'"):
            MujocoPlant(arm.model, state=[StateVariable("w", "wrist", "pos")])
        with pytest.raises(ValueError, match="'pos' or 'vel'"):
            StateVariable("w", "elbow", "acc")

    def test_bad_noise(self):
        with pytest.raises(ValueError, match="force_std"):
            ProcessNoise(force_std=-1.0)
        with pytest.raises(ValueError, match="state_std"):
            ProcessNoise(state_std=np.nan)

    def test_unknown_task(self):
        with pytest.raises(ValueError, match="unknown task 'cartpole'"):
            rompla.make("cartpole")


def test_shipped_model_is_found():
    assert rompla.model_path("cartpole.xml").is_file()
    with pytest.raises(FileNotFoundError):
        rompla.model_path("nope.xml")
