"""Starting anywhere: start boxes, the controller's choice at a reset, re-planning, regulation."""

import copy
from dataclasses import replace

import numpy as np
import pytest

import rompla
from rompla.control.controller import Controller
from rompla.control.replanning import ReplanConfig, nearest_reference
from rompla.learning.model import TrueModel, rollout
from rompla.phases.settings import derive_settings, load_settings


def _true_controller(plant, task, *, seed=0, replan=None, regulate=True, generations=None):
    """GAL-MPC on the true model, tracking a true-model plan from the task's start; without
    ``regulate`` it regulates only inside the goal region (else, on the true model, GAL-MPC
    alone goes for the goal from most starts, and nothing is planned); ``generations`` of its
    GA per step instead of the derived settings'."""
    settings = derive_settings(plant, task)
    replan = replan or settings.phase2.replan
    mpc = settings.phase2.mpc
    if generations is not None:
        mpc = replace(mpc, horizon_ga=replace(mpc.horizon_ga, max_generations=generations))
    if not regulate:
        replan = replace(replan, regulate_periods=0)
    # the cart-pole's equations compiled: GAL-MPC steps them far faster than MuJoCo's rollout
    model = TrueModel.cartpole(plant) if "theta" in plant.state_names else None
    # the first reference planned, not regulated to: a plan's first reference
    controller = Controller.for_plant(
        model, plant, task, config=mpc, rng=seed, replan=replace(replan, regulate_periods=0)
    )
    controller.reset(task.start)
    assert controller.last_start.kind == "plan", controller.last_start
    first = controller.library[-1]
    return Controller.for_plant(
        controller.model, plant, task, first.times, first.states,
        config=mpc, rng=seed, replan=replan,
    )  # fmt: skip


# -- start boxes ---------------------------------------------------------------------------
def test_starts_are_drawn_in_the_box_reproducibly(cartpole) -> None:
    _, task = cartpole
    low = np.array([-np.pi, -1.0, -0.5, -1.5])
    high = np.array([np.pi, 1.0, 0.5, 1.5])
    low[2] = high[2] = 0.25  # a fixed dimension
    boxed = task.with_start_box(low, high)
    draws = np.array([boxed.draw_start(7) for _ in range(3)])
    assert np.array_equal(draws[0], draws[1])  # a seed is one start
    rng = np.random.default_rng(3)
    many = np.array([boxed.draw_start(rng) for _ in range(500)])
    assert np.all((many >= low) & (many <= high))
    assert np.all(many[:, 2] == 0.25)
    assert np.ptp(many[:, 0]) > 0.9 * 2 * np.pi  # it fills the box
    assert not task.has_start_box
    gen = np.random.default_rng(0)
    state = gen.bit_generator.state
    assert np.array_equal(task.draw_start(gen), task.start)
    assert gen.bit_generator.state == state  # without a box no draw is made
    assert rompla.Task.from_dict(boxed.to_dict()).to_dict() == boxed.to_dict()


def test_a_bad_start_box_is_refused(cartpole) -> None:
    _, task = cartpole
    with pytest.raises(ValueError, match="given together"):
        replace(task, start_low=task.start)
    with pytest.raises(ValueError, match="must not exceed"):
        task.with_start_box(task.start + 1, task.start)
    with pytest.raises(ValueError, match="finite"):
        task.with_start_box(task.start * np.nan, task.start)


def test_a_task_file_carries_a_start_box(tmp_path, cartpole) -> None:
    from rompla.tasks.task_file import load_task

    plant, task = cartpole
    names = plant.state_names

    def table(values):
        return "{" + ", ".join(f"{n} = {v}" for n, v in zip(names, values, strict=True)) + "}"

    lines = [f"{f} = {table(getattr(task, f))}" for f in ("start", "goal", "tolerance")]
    lines += [f"{f} = {table(getattr(task, f))}" for f in ("sample_low", "sample_high")]
    lines += ["horizon = 10.0", f"start_low = {table(task.sample_low / 2)}"]
    path = tmp_path / "t.toml"
    path.write_text("\n".join(lines))
    with pytest.raises(ValueError, match="given together"):
        load_task(path, plant)
    path.write_text("\n".join([*lines, f"start_high = {table(task.sample_high / 2)}"]))
    loaded, _ = load_task(path, plant)
    assert np.array_equal(loaded.start_low, task.sample_low / 2)
    assert np.array_equal(loaded.start_high, task.sample_high / 2)


# -- the choice at a reset -----------------------------------------------------------------
def test_a_start_on_a_reference_tracks_it_without_planning(mountain_car) -> None:
    plant, task = mountain_car
    controller = _true_controller(plant, task)
    first = controller.library[0]
    near = first.states[len(first.states) // 2] + 0.2 * controller.fit_tolerance / task.weights
    controller.reset(near)
    choice = controller.last_start
    assert (choice.kind, choice.reference) == ("reference", 0)
    assert choice.distance <= controller.fit_tolerance
    nearest = np.argmin(np.linalg.norm(task.difference(first.states, near) * task.weights, axis=1))
    assert choice.index == nearest  # from its nearest point
    assert controller.reference.index == choice.index
    assert len(controller.library) == 1
    # the learned start tracks the first reference from its first point, as without replan
    controller.reset(task.start)
    assert (controller.last_start.kind, controller.reference.index) == ("reference", 0)


def test_a_reset_far_from_the_references_plans_one_that_reaches_the_goal(mountain_car) -> None:
    plant, task = mountain_car
    controller = _true_controller(plant, task, regulate=False)
    start = np.array([0.3, -0.04])  # coasting back down, away from the goal
    _, _, distance = nearest_reference(controller.library, start, task, task.weights)
    assert distance > controller.fit_tolerance  # the precondition of a re-plan
    record = rompla.run_episode(
        controller, plant, task, seconds=task.horizon, start=start, until_decided=True
    )
    choice = controller.last_start
    assert choice.kind == "plan" and choice.plan.reached_goal and choice.plan_s > 0
    assert np.allclose(controller.library[-1].states[0], start)  # smoothing keeps the start
    assert record.success
    # the planned reference is kept: the same start now reuses it
    controller.reset(start)
    assert controller.last_start.kind == "reference"
    assert controller.last_start.reference == len(controller.library) - 1 == 1


def test_regulation_holds_the_goal_without_a_reference(cartpole) -> None:
    plant, task = cartpole
    controller = _true_controller(plant, task)
    inside = task.goal + 0.5 * task.tolerance * np.array([1.0, -1.0, 1.0, -1.0])
    near = task.goal + np.array([0.05, 0.0, 0.0, -0.5])  # outside the box, off the reference
    assert not task.is_goal(near)
    assert nearest_reference(controller.library, near, task, task.weights)[2] > 2 * 0.15
    for start in (inside, near):
        record = rompla.run_episode(controller, plant, task, seconds=3.0, start=start)
        assert controller.last_start.kind == "regulate"
        assert controller.reference.last == 0  # the goal alone
        assert record.success
    assert len(controller.library) == 1


def test_a_regulation_off_its_predicted_closed_loop_diverged_without_re_planning(cartpole):
    plant, task = cartpole
    controller = _true_controller(plant, task)
    near = task.goal + np.array([0.05, 0.0, 0.0, -0.5])
    state = plant.reset(near)
    controller.reset(state)
    assert controller.last_start.kind == "regulate"
    predicted = controller._expected
    assert np.allclose(predicted[0], near) and task.is_goal(predicted[-1])
    for _ in range(20):  # on its way: the true model predicted it exactly
        state, _ = plant.step(controller.act(state))
    assert not controller.episode_diverged
    knocked = np.array([-np.pi, 0.0, 0.0, -1.0])  # hanging, left of centre
    controller.act(knocked)
    assert controller.episode_diverged
    assert controller._ahead is None and not controller.episode_replans  # GAL-MPC goes on
    controller.reset(near)
    assert not controller.episode_diverged


def test_regulation_can_be_limited_to_the_goal_region(cartpole) -> None:
    plant, task = cartpole
    replan = replace(derive_settings(plant, task).phase2.replan, regulate_periods=0)
    controller = _true_controller(plant, task, replan=replan)
    outside = task.goal + np.array([0.05, 0.0, 0.0, -0.5])
    controller.replan = replace(replan, planner=replace(replan.planner, max_nodes=50))
    controller.reset(outside)
    assert controller.last_start.kind in ("plan", "no_plan")


def test_a_failed_plan_is_tracked_but_not_kept(cartpole) -> None:
    plant, task = cartpole
    replan = derive_settings(plant, task).phase2.replan
    controller = _true_controller(plant, task, regulate=False)
    controller.replan = replace(
        controller.replan, attempts=2, planner=replace(replan.planner, max_nodes=3)
    )
    start = np.array([1.0, 0.0, 0.0, -1.0])
    controller.reset(start)
    choice = controller.last_start
    assert choice.kind == "no_plan" and not choice.plan.reached_goal
    assert len(controller.library) == 1
    assert np.allclose(controller.reference.states[0], start)
    assert np.isfinite(controller.act(start)).all()


def test_without_replan_every_reset_tracks_the_first_reference(mountain_car) -> None:
    plant, task = mountain_car
    controller = _true_controller(plant, task)
    controller.replan = None
    controller.reset(np.array([0.3, -0.04]))
    assert controller.last_start is None
    assert controller.reference.index == 0 and len(controller.library) == 1
    assert np.array_equal(controller.reference.states, controller.library[0].states)


def test_the_library_is_saved_and_read_back(tmp_path, mountain_car) -> None:
    from rompla.learning.model import LWPRModel

    plant, task = mountain_car
    rng = np.random.default_rng(0)
    states = task.sample(rng, 800)
    actions = rng.uniform(-1, 1, (800, 1))
    model = LWPRModel.for_task(plant, task, init_D=25.0)
    model.update(states, actions, plant.transition(states, actions))
    true = _true_controller(plant, task, regulate=False)
    true.reset(np.array([0.3, -0.04]))
    first, second = true.library
    settings = derive_settings(plant, task)
    controller = Controller.for_plant(
        model, plant, task, first.times, first.states, config=settings.phase2.mpc, rng=1,
        replan=true.replan, library=[second],
    )  # fmt: skip
    controller.save(tmp_path / "c")
    loaded = Controller.load(tmp_path / "c")
    assert loaded.replan == controller.replan
    assert len(loaded.library) == 2
    for a, b in zip(loaded.library, controller.library, strict=True):
        assert np.array_equal(a.states, b.states) and np.array_equal(a.times, b.times)
    start = second.states[3]
    for c in (controller, loaded):
        c.reset(start)
        assert (c.last_start.kind, c.last_start.reference) == ("reference", 1)
    assert np.array_equal(controller.act(start), loaded.act(start))
    for c in (controller, loaded):  # the first reference from its start: tracked, not another
        c.reset(first.states[0])
        assert (c.last_start.kind, c.last_start.reference) == ("reference", 0)
        assert np.array_equal(c.reference.states, first.states)
        c.act(first.states[0])
        assert not c.episode_diverged
    # a new controller tracks its first reference too, before any reset
    fresh = Controller.load(tmp_path / "c")
    assert np.array_equal(fresh.reference.states, first.states)


def test_the_replan_settings_are_read_from_a_file(tmp_path, cartpole) -> None:
    plant, task = cartpole
    path = tmp_path / "s.toml"
    path.write_text("[phase2.replan]\nattempts = 5\nplanner = {max_nodes = 300}\n")
    settings = load_settings(path, base=derive_settings(plant, task))
    assert settings.phase2.replan.attempts == 5
    assert settings.phase2.replan.planner.max_nodes == 300
    assert settings.phase2.replan.planner.batch_size == 16  # the rest from the base
    path.write_text("[phase2.replan]\nattempt = 5\n")
    with pytest.raises(ValueError, match="attempt"):
        load_settings(path, base=derive_settings(plant, task))
    with pytest.raises(ValueError, match="attempts"):
        ReplanConfig(attempts=0)


def test_the_reference_a_true_model_plans_is_tracked_on_the_plant(cartpole) -> None:
    """The whole chain on the cart-pole, noise included: a random start, a plan on the true
    model, the smoothed path tracked to the goal and held."""
    plant, task = cartpole
    controller = _true_controller(plant, task, regulate=False)
    start = np.array([2.34, -1.56, 0.45, 0.55])
    plant.set_noise(rompla.ProcessNoise(force_std=1.0))
    plant.reset(start, seed=0)
    record = rompla.run_episode(controller, plant, task, seconds=8.0, start=start)
    assert controller.last_start.kind == "plan"
    assert record.success


def test_true_model_plans_are_reproducible(mountain_car) -> None:
    plant, task = mountain_car
    a, b = (_true_controller(plant, task, seed=3, regulate=False) for _ in range(2))
    for c in (a, b):
        c.reset(np.array([0.3, -0.04]))
    assert np.array_equal(a.library[-1].states, b.library[-1].states)
    assert isinstance(a.model, TrueModel)


def test_a_diverged_episode_replans_ahead_and_reaches_the_goal(cartpole) -> None:
    """The state is knocked far off the reference mid-episode: the controller commits to its
    horizon plan's next actions, plans from where they lead, and tracks the new reference.
    One GA generation per step: with the derived three, GAL-MPC on the true model swung the
    pole up again by itself, although no tree reached the goal in its lead."""
    plant, task = cartpole
    controller = _true_controller(plant, task, regulate=False, generations=1)
    controller.replan = replace(controller.replan, diverge_tolerance=0.45, lead_batches=5)
    state = plant.reset(task.start)
    controller.reset(state)
    assert controller.last_start.kind == "reference"
    for _ in range(40):
        state, _ = plant.step(controller.act(state))
    assert not controller.episode_replans and controller._ahead is None
    state = plant.reset(np.array([-np.pi, 0.0, 0.0, -1.0]))  # knocked down, left of centre
    assert not controller.episode_diverged
    action = controller.act(state)  # tracks on, sees the divergence
    assert controller.episode_diverged
    committed = controller.last_plan.copy()  # the whole horizon plan: 50 periods
    np.testing.assert_array_equal(action, committed[0])
    twin = copy.deepcopy(controller)  # a copy mid-re-plan (a bench's learning curve makes one)
    np.testing.assert_array_equal(twin.act(state), committed[1])
    states, leads = [state], []
    for t in range(1, 400):
        state, valid = plant.step(action)
        assert valid
        states.append(state)
        leads.append(controller.planning_ahead)
        action = controller.act(state)
        if t < len(committed):  # the lead: the committed actions, open loop
            np.testing.assert_array_equal(action, committed[t])
    assert len(controller.episode_replans) == 1 and controller.episode_replans[0].reached_goal
    # the lead's steps (periods 1-49 of the plan), then the reference's end of the lead
    assert leads == [True] * (len(committed) - 1) + [False] * (len(leads) - len(committed) + 1)
    assert len(controller.library) == 2  # the new reference, kept
    tail = np.array(states[-50:])
    assert np.all(task.is_goal(tail[-1:])) and np.all(task.holds(tail))


def test_past_the_references_end_a_re_plan_leads_one_block(cartpole) -> None:
    """A swing-up that overshot the top after the reference ended: the target is the goal,
    so the lead run open loop is one block of the horizon plan, not all of it, and GAL-MPC
    (on the true model) catches the pole."""
    plant, task = cartpole
    controller = _true_controller(plant, task)
    overshot = np.array([0.3, 2.5, -2.0, -0.4])  # past upright, the cart running left
    assert not task.is_goal(overshot)
    end, middle = controller.reference.last, controller.reference.last // 2
    lead = {}
    for index in (end, middle):
        controller.reset(task.start)
        controller.reference.reset(index=index)
        state = plant.reset(overshot)
        controller.act(state)
        assert controller.reference.distance(controller.reference.point, state) > 0.45
        assert controller.episode_diverged and controller.planning_ahead
        lead[index] = 1 + len(controller._ahead.actions)  # the first is acted on already
    assert lead[end] == controller.config.block_steps
    assert lead[middle] == len(controller.last_plan)  # mid-reference: the whole plan
    controller.reset(task.start)
    controller.reference.reset(index=end)
    state, states = plant.reset(overshot), []
    for _ in range(150):
        state, valid = plant.step(controller.act(state))
        assert valid
        states.append(state)
    tail = np.array(states[-50:])
    assert np.all(task.is_goal(tail)) and np.all(task.holds(tail))


def test_planning_ahead_uses_the_planners_fast_predictions(mountain_car_learned, monkeypatch):
    """A re-plan ahead predicts its lead as its planner does, in LWPR's local-linear form: the
    exact form's typed list compiles in a new process, which stalled the first re-plan by over
    a second.  The lead's end equals the exact prediction to rounding."""
    from rompla.control.controller import load_controller
    from rompla.learning.model import LWPRModel

    controller = load_controller(mountain_car_learned)
    state = controller.task.start.copy()
    controller.reset(state)
    controller.act(state)
    lead = controller.last_plan[: controller.replan.lead_periods]
    exact = rollout(controller.model, state[None], lead[:, None])[-1, 0]
    original = LWPRModel.compiled

    def local_only(self, *, local=False):
        assert local, "the exact form was asked for while planning ahead"
        return original(self, local=local)

    monkeypatch.setattr(LWPRModel, "compiled", local_only)
    controller._plan_ahead(state)
    assert controller._ahead is not None
    np.testing.assert_allclose(controller._ahead.root, exact, rtol=0, atol=1e-9)


def _kernel_signatures() -> dict:
    """Every compiled variant of every numba kernel of rompla loaded in this process."""
    import sys

    from numba.core.dispatcher import Dispatcher

    return {
        (module, name): list(value.signatures)
        for module, mod in list(sys.modules.items())
        if module.startswith("rompla.")
        for name, value in vars(mod).items()
        if isinstance(value, Dispatcher)
    }


def test_warm_up_loads_what_a_step_needs_and_changes_nothing(mountain_car_learned) -> None:
    """``warm_up`` steps and re-plans a copy: the controller then acts exactly as one never
    warmed up, and its steps and re-plans need no compiled kernel it has not loaded.  numba
    compiles or loads one per type signature, and a read-only array is a type of its own: a
    task's arrays are read-only, a plant's state and a copied controller's arrays are not."""
    from rompla.control.controller import load_controller

    warmed, plain = load_controller(mountain_car_learned), load_controller(mountain_car_learned)
    assert warmed.warm_up() is warmed
    loaded = _kernel_signatures()
    # one variant of the population cost for all (here: this run's learning, a loaded
    # controller, its copy), each compiled once after installation, in ~20 s
    assert len(loaded["rompla.control._cost_kernels", "population_costs"]) == 1
    actions = []
    for controller in (warmed, plain):
        plant, task = rompla.make(controller.task.name)
        controller.replan = replace(controller.replan, diverge_tolerance=1e-9)  # re-plans
        state = task.start  # read-only
        controller.reset(state)
        actions.append([])
        for _ in range(60):
            actions[-1].append(controller.act(state))
            state, _ = plant.step(actions[-1][-1])
        assert controller.episode_diverged and controller.episode_replans
    assert _kernel_signatures() == loaded
    np.testing.assert_array_equal(actions[0], actions[1])
    assert warmed.rng.bit_generator.state == plain.rng.bit_generator.state
