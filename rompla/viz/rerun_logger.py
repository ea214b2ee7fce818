"""The one module that imports ``rerun``: it streams runs to an ``.rrd`` file or a viewer."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from scipy.spatial.transform import Rotation

from rompla.phases.evidence import success_interval
from rompla.viz.logger import split_at_wraps

__all__ = ["RerunLogger"]

_TIME = "sim_time"
_ITERATION = "iteration"
_TREE_COLOR = [90, 140, 220]
_PLAN_COLOR = [240, 200, 40]  # the paper's yellow planned trajectory
_EXEC_COLOR = [220, 50, 50]  # and its red executed one
_WINDOW = 25  # iterations per min/mean/max window of Fig. 14


class RerunLogger:
    """Records to ``save_path`` (an ``.rrd`` file) and/or a spawned viewer.

    Args:
        app_id: the Rerun application id.
        save_path: the ``.rrd`` file to write; parent folders are created.
        spawn: also start a viewer (off by default: runs are headless).
        projections: pairs of state names to draw trees and trajectories on (default: those of
            the paper's figures that exist: (theta_dot, x) and (theta, theta_dot); else the
            first two states).

    Raises:
        ValueError: neither a file nor a viewer was asked for.
    """

    def __init__(
        self,
        app_id: str = "rompla",
        *,
        save_path: str | Path | None = None,
        spawn: bool = False,
        projections: Sequence[tuple[str, str]] | None = None,
    ) -> None:
        if save_path is None and not spawn:
            raise ValueError(
                "RerunLogger needs save_path or spawn=True (use NullLogger for neither)"
            )
        self.save_path = None if save_path is None else Path(save_path)
        self.rec = rr.RecordingStream(app_id)
        if spawn:
            self.rec.spawn()
        if self.save_path is not None:
            self.save_path.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(str(self.save_path))
        self.projections = None if projections is None else [tuple(p) for p in projections]
        self._final_errors: list[float] = []
        self._blueprint_sent = False

    def __enter__(self) -> RerunLogger:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def log_run(
        self,
        path: str,
        times: np.ndarray,
        states: np.ndarray,
        actions: np.ndarray,
        *,
        state_names: Sequence[str],
        action_names: Sequence[str],
    ) -> None:
        """Time series of each state and action under ``path/state/<name>``, ``path/action/…``."""
        times = np.asarray(times, dtype=float)
        for name, column in zip(state_names, np.asarray(states).T):
            self._series(f"{path}/state/{name}", times, column, name)
        for name, column in zip(action_names, np.asarray(actions).T):
            self._series(f"{path}/action/{name}", times[: len(column)], column, name)

    def _series(self, entity: str, times: np.ndarray, values: np.ndarray, name: str) -> None:
        self.rec.log(entity, rr.SeriesLines(names=name), static=True)
        self.rec.send_columns(
            entity,
            indexes=[rr.TimeColumn(_TIME, duration=times)],
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)),
        )

    def log_scene(self, path: str, times: np.ndarray, scene: object) -> None:
        """The model's geoms (a :class:`~rompla.plants.mujoco_plant.Scene`), one frame per time:
        capsules and cylinders as thick segments, boxes, spheres and ellipsoids as solids."""
        kinds = np.array(scene.kinds)
        colors = np.round(255 * scene.rgba).astype(np.uint8)
        rod = np.isin(kinds, ("capsule", "cylinder"))
        box, round_ = kinds == "box", np.isin(kinds, ("sphere", "ellipsoid"))
        half_sizes = np.where((kinds == "sphere")[:, None], scene.sizes[:, :1], scene.sizes)
        for t, position, rotation in zip(times, scene.positions, scene.rotations):
            self.rec.set_time(_TIME, duration=float(t))
            if rod.any():
                axis = rotation[rod, :, 2] * scene.sizes[rod, 1:2]
                ends = np.stack([position[rod] - axis, position[rod] + axis], axis=1)
                self.rec.log(
                    f"{path}/rods",
                    rr.LineStrips3D(ends, radii=scene.sizes[rod, 0], colors=colors[rod]),
                )
            for mask, name, archetype in (
                (box, "boxes", rr.Boxes3D),
                (round_, "round", rr.Ellipsoids3D),
            ):
                if mask.any():
                    self.rec.log(
                        f"{path}/{name}",
                        archetype(
                            centers=position[mask],
                            half_sizes=half_sizes[mask],
                            quaternions=[_quaternion(r) for r in rotation[mask]],
                            colors=colors[mask],
                            fill_mode="solid",
                        ),
                    )

    # -- phase 1 ------------------------------------------------------------------------------
    def _pairs(self, names: Sequence[str]) -> list[tuple[int, int]]:
        wanted = self.projections or [("theta_dot", "x"), ("theta", "theta_dot")]
        pairs = [(names.index(a), names.index(b)) for a, b in wanted if a in names and b in names]
        if self.projections is not None and len(pairs) < len(self.projections):
            raise ValueError(f"projections {self.projections} name states not in {list(names)}")
        return pairs or [(0, 1)]

    def _send_blueprint(self, names: Sequence[str], pairs: list[tuple[int, int]]) -> None:
        views = [
            rrb.Spatial2DView(origin=f"phase1/projection/{names[i]}-{names[j]}",
                              name=f"tree: {names[i]} vs {names[j]}")
            for i, j in pairs
        ]  # fmt: skip
        self.rec.send_blueprint(
            rrb.Blueprint(
                rrb.Horizontal(
                    rrb.Vertical(*views),
                    rrb.Vertical(
                        rrb.TimeSeriesView(origin="phase1/errors", name="phase 1 errors (Fig. 14)"),
                        rrb.TimeSeriesView(origin="phase2", name="phase 2 tracking MSE (Fig. 15)"),
                        rrb.TimeSeriesView(origin="model", name="model size"),
                    ),
                    rrb.Vertical(
                        rrb.TimeSeriesView(origin="plant/state", name="state (Fig. 12)"),
                        rrb.TimeSeriesView(origin="plant/action", name="action"),
                        rrb.Spatial3DView(origin="plant/animation", name="the plant (Fig. 13)"),
                    ),
                )
            )
        )
        self._blueprint_sent = True

    def log_kipla_iteration(
        self, record: object, plan: object, execution: object, *, task: object, dt: float
    ) -> None:
        """The tree, planned (yellow) and executed (red) trajectories, projected on the state
        pairs, and the error curves, on the ``iteration`` timeline."""
        names = list(task.state_names)
        if not self._blueprint_sent:
            self._send_blueprint(names, self._pairs(names))
        self.rec.set_time(_ITERATION, sequence=int(record.iteration))
        paths = {"plan": (plan.states, _PLAN_COLOR), "executed": (execution.states, _EXEC_COLOR)}
        self._log_projections("phase1/projection", plan.tree, paths, task=task)
        self._log_errors(record)

    def _log_projections(self, root: str, tree: object, paths: dict, *, task: object) -> None:
        """A tree and named paths (``name -> (states (T, nx), colour)``), projected on the
        state pairs under ``root``."""
        names = list(task.state_names)
        edges = [tree.edge(i) for i in range(1, len(tree))]
        for i, j in self._pairs(names):
            base = f"{root}/{names[i]}-{names[j]}"
            periodic = np.asarray(task.periodic)[[i, j]]
            strips = [s for e in edges for s in split_at_wraps(e[:, [i, j]], periodic)]
            self.rec.log(f"{base}/tree", rr.LineStrips2D(strips, radii=0.005, colors=_TREE_COLOR))
            for name, (states, color) in paths.items():
                pieces = split_at_wraps(np.asarray(states)[:, [i, j]], periodic)
                self.rec.log(f"{base}/{name}", rr.LineStrips2D(pieces, radii=0.02, colors=color))

    def _log_errors(self, record: object) -> None:
        self.rec.log("phase1/errors/final_error", rr.Scalars(record.final_error))
        if np.isfinite(record.divergence):
            self.rec.log("phase1/errors/plan_divergence", rr.Scalars(record.divergence))
        self.rec.log("phase1/real_interaction_s", rr.Scalars(record.real_interaction_s))
        self.rec.log("model/receptive_fields", rr.Scalars(record.model_rfs))
        self._final_errors.append(record.final_error)
        if len(self._final_errors) % _WINDOW == 0:
            window = np.array(self._final_errors[-_WINDOW:])
            for stat in ("min", "mean", "max"):
                value = float(getattr(window, stat)())
                self.rec.log(f"phase1/errors/window_{stat}", rr.Scalars(value))

    # -- phase 2 ------------------------------------------------------------------------------
    def log_reference(
        self, times: np.ndarray, raw: np.ndarray, smoothed: np.ndarray, *, task: object
    ) -> None:
        """The phase-1 trajectory and its smoothed reference, per state, on ``sim_time``."""
        for k, name in enumerate(task.state_names):
            self._series(f"reference/raw/{name}", times, raw[:, k], f"{name} (phase 1)")
            self._series(f"reference/smoothed/{name}", times, smoothed[:, k], f"{name} (smoothed)")

    def log_phase2_episode(self, episode: object, record: object, *, task: object) -> None:
        """Tracking MSE (Fig. 15), success and model size per episode, on ``episode``."""
        self.rec.set_time("episode", sequence=int(episode.episode))
        if np.isfinite(episode.tracking_mse):
            self.rec.log("phase2/tracking_mse", rr.Scalars(episode.tracking_mse))
        self.rec.log("phase2/success", rr.Scalars(float(episode.success)))
        # the stop rule's evidence: successes in a row against those it asks for, the imagined
        # episodes' success rate with the low end of its interval, and the episode it stopped at
        self.rec.log("phase2/successes_in_a_row", rr.Scalars(episode.successes_in_a_row))
        self.rec.log("phase2/required_in_a_row", rr.Scalars(episode.required_in_a_row))
        if episode.imagined_success is not None:
            low, _ = success_interval(episode.imagined_wins, episode.imagined_run)
            self.rec.log("phase2/imagined_success", rr.Scalars(episode.imagined_success))
            self.rec.log("phase2/imagined_success_low", rr.Scalars(low))
        if episode.sibling_run:
            low, _ = success_interval(episode.sibling_wins, episode.sibling_run)
            self.rec.log("phase2/sibling_success_low", rr.Scalars(low))
        # the real hold's spread, and the widest of the model's own (imagined_calibration)
        if episode.hold_spread is not None:
            self.rec.log("phase2/hold_spread", rr.Scalars(episode.hold_spread))
        if episode.calibration_spread is not None:
            self.rec.log("phase2/calibration_spread", rr.Scalars(episode.calibration_spread))
        # successes the model has not learned yet: they verify the model as it is
        self.rec.log("phase2/pending_steps", rr.Scalars(episode.pending_steps))
        if episode.stop:
            self.rec.log(
                "phase2/stop",
                rr.TextLog(
                    f"stopped after episode {episode.episode}: {episode.successes_in_a_row} "
                    f"successes in a row ({episode.required_in_a_row} asked for), "
                    f"{episode.imagined_wins} of {episode.imagined_run} imagined episodes, "
                    f"{episode.sibling_wins} of {episode.sibling_run} in sibling models, "
                    f"{episode.real_interaction_s:.1f} s of phase-2 interaction"
                ),
            )
        self.rec.log("phase2/act_ms", rr.Scalars(episode.act_ms))
        self.rec.log("model/receptive_fields", rr.Scalars(episode.model_rfs))

    def log_replan(self, episode: int, choice: object, reference: object, *, task: object) -> None:
        """A phase-2 episode's new start: the tree planned from it and the smoothed reference
        tracked (yellow), projected on the state pairs, on ``episode``, and a text entry."""
        self.rec.set_time("episode", sequence=int(episode))
        if choice.plan is not None:
            paths = {"reference": (reference.states, _PLAN_COLOR)}
            self._log_projections("phase2/replan/projection", choice.plan.tree, paths, task=task)
        self.rec.log(
            "phase2/replan",
            rr.TextLog(
                f"episode {episode} began by {choice.kind} from {np.round(reference.states[0], 2)}"
                f" in {choice.plan_s:.2f} s"
            ),
        )

    def log_replan_ahead(self, episode: int, plans: Sequence[object], *, task: object) -> None:
        """Re-plan ``k`` of phase-2 episode ``episode`` under ``phase2/replan_ahead/k``: its
        tree and path (yellow) projected on the state pairs, and a text entry for them all."""
        self.rec.set_time("episode", sequence=int(episode))
        for k, plan in enumerate(plans):
            paths = {"path": (plan.states, _PLAN_COLOR)}
            self._log_projections(
                f"phase2/replan_ahead/{k}/projection", plan.tree, paths, task=task
            )
        reached = ", ".join("goal" if p.reached_goal else "no goal" for p in plans)
        self.rec.log(
            "phase2/replan_ahead",
            rr.TextLog(f"episode {episode} re-planned ahead {len(plans)} times: {reached}"),
        )

    def close(self) -> None:
        """Flush everything to the file or viewer."""
        self.rec.flush()
        self.rec.disconnect()


def _quaternion(rotation: np.ndarray) -> rr.Quaternion:
    """A rotation matrix as Rerun's quaternion (x, y, z, w)."""
    w, x, y, z = Rotation.from_matrix(rotation).as_quat(scalar_first=True)
    return rr.Quaternion(xyzw=[x, y, z, w])
