"""Settings derived from the plant and the task: no name matters, the MJCF's facts do."""

from dataclasses import replace

import mujoco
import numpy as np
import pytest

import rompla
from rompla.learning.structure import derive_structure, hinges_in_series
from rompla.phases.kipla import KiPLA
from rompla.phases.pipeline import new_model
from rompla.phases.settings import Settings, derive_settings, load_settings
from rompla.plants.builder import cart_double_pole_mjcf, pendulum_mjcf, two_link_mjcf

TIMING = ("planning_s", "learning_s")


def _untimed(kipla):
    return [{k: v for k, v in vars(r).items() if k not in TIMING} for r in kipla.history]


def test_a_renamed_task_gets_an_identical_run():
    plant, task = rompla.make("cartpole-swingup")
    runs = []
    for name in ("cartpole-swingup", "my-own-robot"):
        renamed = replace(task, name=name)
        settings = derive_settings(plant, renamed)
        config = replace(settings.kipla, max_iterations=3)
        model = new_model(plant, renamed, settings=settings)
        kipla = KiPLA(plant, renamed, model, config=config, rng=0)
        kipla.run()
        runs.append((settings, kipla))
    (a, ka), (b, kb) = runs
    assert a == b
    assert _untimed(ka) == _untimed(kb) and len(ka.history) == 3
    states = plant.reset(task.start)[None]
    np.testing.assert_array_equal(
        ka.model.predict_next(states, np.ones((1, 1))),
        kb.model.predict_next(states, np.ones((1, 1))),
    )


def _plant(text: str) -> rompla.MujocoPlant:
    return rompla.MujocoPlant(mujoco.MjModel.from_xml_string(text))


def _two_link_task() -> dict:
    names = ("shoulder", "elbow", "shoulder_dot", "elbow_dot")
    return dict(
        state_names=names,
        start=np.array([np.pi - 0.01, 0, 0, 0]),
        goal=np.zeros(4),
        tolerance=np.array([0.2, 0.2, 1.0, 1.0]),
        weights=np.full(4, 0.1),
        sample_low=np.array([-np.pi, -np.pi, -10, -10]),
        sample_high=np.array([np.pi, np.pi, 10, 10]),
        periodic=np.array([True, True, False, False]),
        hold=None,
    )


def test_derived_time_scale_and_noise_follow_the_plant_and_task():
    plant, task = rompla.make("cartpole-swingup")  # dt 20 ms, horizon 10 s, force ±10 N
    s = derive_settings(plant, task)
    assert s.kipla.planner.hold_steps == 5 and s.phase2.mpc.block_steps == 5  # 0.1 s
    assert s.phase2.learning_noise == pytest.approx(1.0)
    assert s.phase2.episode_seconds == task.horizon
    slow = derive_settings(plant, replace(task, horizon=40.0))
    assert slow.kipla.planner.hold_steps == 20
    # a learning success holds three tenths of the horizon; the dreams judge the task's hold
    assert (s.phase2.success_hold, slow.phase2.success_hold) == pytest.approx((3.0, 12.0))
    assert s.phase2.until_decided and not s.phase2.full_hold_stop
    car, car_task = rompla.make("mountain-car")  # dt 1 s, horizon 400 s, action ±1
    c = derive_settings(car, car_task)
    assert c.kipla.planner.hold_steps == 4 and c.phase2.learning_noise == pytest.approx(0.1)
    assert c.structure is None  # not an MJCF model: the plain model
    # the GA: thirty generations a held action, warm-started from step to step
    ga = [x.phase2.mpc.horizon_ga.max_generations for x in (s, slow, c)]
    assert ga == [30 // 5, round(30 / 20), round(30 / 4)] == [6, 2, 8]
    arm = rompla.MujocoPlant(mujoco.MjModel.from_xml_string(two_link_mjcf(torque_limits=(6, 3))))
    a = derive_settings(arm, replace(task, **_two_link_task()))
    # a tenth of each motor's half-range, and the GA's generations per action dimension
    assert a.phase2.learning_noise == pytest.approx((0.6, 0.3))
    assert a.phase2.mpc.horizon_ga.max_generations == 2 * s.phase2.mpc.horizon_ga.max_generations
    # a goal that needs a quarter of the half-range to hold: a dither, and the feedback plan
    for x in (s, a):
        assert x.phase2.dither_steady == x.phase2.mpc.goal_feedback_steady == 0.25
        assert x.phase2.mpc.goal_feedback and x.phase2.mpc.goal_offset and x.phase2.mpc.goal_hold
        assert not x.phase2.learning_dither
    # ... where the task holds its goal: the mountain car's flag is only reached
    assert c.phase2.dither_steady is None
    assert not (c.phase2.mpc.goal_feedback or c.phase2.mpc.goal_offset or c.phase2.mpc.goal_hold)
    # two links in series: phase 1 executes with feedback; one link as the paper does
    assert (a.kipla.execution, s.kipla.execution, c.kipla.execution) == (
        "feedback",
        "open_loop",
        "open_loop",
    )
    assert [
        hinges_in_series(p)
        for p in (arm, plant, car, _plant(cart_double_pole_mjcf()), _plant(pendulum_mjcf()))
    ] == [2, 1, 0, 2, 1]


def test_budgets_scale_with_the_dimensions_and_the_horizon():
    plant, task = rompla.make("cartpole-swingup")  # 4 states, 1 action, 100 holds per horizon
    s = derive_settings(plant, task)
    # the factors are the paper's cart-pole's budgets divided by its sizes:
    # 40 nodes per hold, 30 iterations and 5 episodes per model input
    assert (s.kipla.planner.max_nodes, s.kipla.max_iterations, s.phase2.max_episodes) == (
        4000,
        150,
        25,
    )
    car, car_task = rompla.make("mountain-car")  # 2 states, 1 action, 100 holds per horizon
    c = derive_settings(car, car_task)
    assert (c.kipla.planner.max_nodes, c.kipla.max_iterations, c.phase2.max_episodes) == (
        4000,
        90,
        15,
    )
    # the hold time scales with the horizon, so the number of holds and the budget stay...
    assert derive_settings(plant, replace(task, horizon=40.0)).kipla.planner.max_nodes == 4000
    # ...until a hold is one control period: a 1 s horizon spans 50 periods of 20 ms
    short = derive_settings(plant, replace(task, horizon=1.0)).kipla.planner
    assert short.hold_steps == 1 and short.max_nodes == 40 * 50


def test_structure_of_the_cartpole_by_name_whatever_the_order():
    plant, task = rompla.make("cartpole-swingup")
    s = derive_structure(plant, task)
    assert s.kinematic == (("theta", "theta_dot"), ("x", "x_dot"))
    # the cart's position never matters; its speed only through 0.5 mN of friction: dropped
    assert s.inputs == ("theta", "theta_dot")
    assert s.circular == ("theta",)  # a free hinge: its sine and cosine
    assert derive_structure(plant, task, circular=False).circular == ()
    assert derive_settings(plant, task).structure == s
    dmc, dmc_task = rompla.make("dmc:cartpole-swingup")
    d = derive_structure(dmc, dmc_task)
    assert d.inputs == ("hinge_1", "hinge_1_dot")
    assert set(d.kinematic) == {("slider", "slider_dot"), ("hinge_1", "hinge_1_dot")}
    assert d.circular == ("hinge_1",)


CART = """
<mujoco>
  <option timestep="0.01"/>
  <default><geom contype="0" conaffinity="0"/></default>
  <worldbody>
    <body name="cart">
      <joint name="slider" type="slide" axis="1 0 0" range="-2 2" damping="{damping}"
             stiffness="{stiffness}"/>
      <geom type="box" size="0.1 0.1 0.1" mass="1"/>
      <body name="pole">
        <joint name="hinge" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.02" mass="0.1"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="slider" ctrlrange="-10 10"/></actuator>
</mujoco>
"""


def _cart(damping=0.0, stiffness=0.0):
    model = mujoco.MjModel.from_xml_string(CART.format(damping=damping, stiffness=stiffness))
    plant = rompla.MujocoPlant(model)
    return plant, _box_task(plant, np.array([2.0, np.pi, 5.0, 10.0]))


def _box_task(plant, high):
    """A task on ``plant`` whose sampling box is ``[-high, high]`` (the rest is irrelevant)."""
    n = plant.state_dim
    return rompla.Task(
        name="box",
        state_names=plant.state_names,
        start=np.zeros(n),
        goal=np.zeros(n),
        tolerance=np.ones(n),
        weights=np.ones(n),
        sample_low=-high,
        sample_high=high,
        periodic=plant.periodic,
    )


def test_structure_keeps_what_the_model_makes_matter():
    plant, task = _cart()
    assert plant.state_names == ("slider", "hinge", "slider_dot", "hinge_dot")
    assert derive_structure(plant, task).inputs == ("hinge", "hinge_dot")
    # viscous friction of 0.5 N s/m at 5 m/s is 2.5 N of a 10 N actuator: the speed matters
    assert derive_structure(*_cart(damping=0.5)).inputs == ("hinge", "slider_dot", "hinge_dot")
    # a spring on the slider: its position matters too (the plain inputs)
    assert derive_structure(*_cart(stiffness=3.0)).inputs is None
    # a slide on a moving link changes the link's inertia: kept
    arm = CART.replace(
        '<body name="cart">',
        '<body name="base"><joint name="turn" type="hinge" '
        'axis="0 0 1"/><geom size="0.05" mass="0.1"/><body name="cart">',
    )
    arm = arm.replace(
        "</body>\n    </body>\n  </worldbody>", "</body>\n    </body>\n    </body>\n  </worldbody>"
    )
    model = mujoco.MjModel.from_xml_string(arm.format(damping=0.0, stiffness=0.0))
    moving = rompla.MujocoPlant(model)
    assert derive_structure(moving, _box_task(moving, np.full(6, 3.0))).inputs is None


@pytest.mark.parametrize(
    ("hinge", "circular"),
    [
        ('axis="0 1 0"', ("hinge",)),
        ('axis="0 1 0" stiffness="0.2"', ()),  # a spring: the angle itself matters
        ('axis="0 1 0" range="-1 1"', ()),  # limited: not periodic
    ],
    ids=["free", "spring", "limited"],
)
def test_a_hinge_is_circular_when_only_its_rotation_acts(hinge, circular):
    xml = CART.replace('axis="0 1 0"/>', f"{hinge}/>").format(damping=0.0, stiffness=0.0)
    plant = rompla.MujocoPlant(mujoco.MjModel.from_xml_string(xml))
    task = _box_task(plant, np.array([2.0, 1.0, 3.0, 3.0]))
    assert derive_structure(plant, task, circular=True).circular == circular


def test_settings_files_round_trip_and_name_bad_fields(tmp_path):
    plant, task = rompla.make("cartpole-swingup")
    settings = derive_settings(plant, task)
    assert Settings.from_dict(settings.to_dict()) == settings
    toml = tmp_path / "s.toml"
    toml.write_text(
        "[kipla]\nmax_iterations = 7\n[kipla.planner]\nhold_steps = [2, 3]\n"
        "[phase2.mpc.horizon_ga]\nmax_generations = 2\n"
        '[structure]\ninputs = ["theta"]\nkinematic = [["x", "x_dot"]]\n'
    )
    loaded = load_settings(toml)
    assert loaded.kipla.max_iterations == 7 and loaded.kipla.planner.hold_steps == (2, 3)
    assert loaded.phase2.mpc.horizon_ga.max_generations == 2
    assert loaded.structure.kinematic == (("x", "x_dot"),)
    # one field of the derived structure replaced, the others kept
    plain_angle = tmp_path / "c.toml"
    plain_angle.write_text("[structure]\ncircular = []\n")
    off = load_settings(plain_angle, base=settings)
    assert settings.structure.circular == ("theta",)
    assert off.structure == replace(settings.structure, circular=())
    for text, match in [
        (
            "[kipla]\nmax_iteration = 7\n",
            r"unknown field\(s\) \['max_iteration'\] in settings.kipla",
        ),
        ("[kipla.planner]\nn_candidate = 7\n", "settings.kipla.planner"),
        ("[phase2]\nmax_episodes = 0\n", "settings.phase2"),
        ("speed = 1\n", r"unknown field\(s\) \['speed'\] in settings$"),
        ("[kipla\n", "not a settings file"),
    ]:
        toml.write_text(text)
        with pytest.raises(ValueError, match=match):
            load_settings(toml)
    with pytest.raises(FileNotFoundError):
        load_settings(tmp_path / "none.toml")
    with pytest.raises(ValueError, match="not state names"):
        new_model(
            plant,
            task,
            settings=replace(settings, structure=replace(settings.structure, inputs=("phi",))),
        )
