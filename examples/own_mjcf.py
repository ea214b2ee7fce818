"""Learning on one's own MJCF model: a torque-limited pendulum swing-up, from scratch.

Any MJCF model is a plant: the state comes from its named joints, the action bounds from the
actuators' ``ctrlrange``, the control period from ``frame_skip``.  A :class:`rompla.Task` says
where to go.

Usage::

    python examples/own_mjcf.py --iterations 40
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

import rompla
from rompla.phases.settings import derive_settings
from rompla.viz import NullLogger

PENDULUM = """
<mujoco model="pendulum">
  <compiler angle="radian" inertiafromgeom="true"/>
  <option timestep="0.01" integrator="RK4" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="arm">
      <joint name="hinge" type="hinge" axis="0 1 0" damping="0.05"/>
      <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.03" mass="0.5"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="hinge" ctrlrange="-1.5 1.5"/>
  </actuator>
</mujoco>
"""


def pendulum(path: Path) -> tuple[rompla.MujocoPlant, rompla.Task]:
    path.write_text(PENDULUM)
    plant = rompla.MujocoPlant(path, frame_skip=5)  # 50 ms control period
    low = np.array([-np.pi, -10.0])
    task = rompla.Task(
        name="pendulum-swingup",
        state_names=plant.state_names,
        start=[np.pi - 1e-3, 0.0],
        goal=[0.0, 0.0],
        tolerance=[0.2, 1.0],
        weights=2.0 / (2 * -low),
        sample_low=low,
        sample_high=-low,
        periodic=plant.periodic,
        horizon=6.0,
    )
    return plant, task


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--record", metavar="PATH", help="record to this .rrd file")
    parser.add_argument("--spawn", action="store_true", help="also open a Rerun viewer")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        plant, task = pendulum(Path(tmp) / "pendulum.xml")
        # The settings follow from the model and the task: nothing here is tuned for it.
        settings = derive_settings(plant, task)
        kipla_config = replace(settings.kipla, max_iterations=args.iterations)
        settings = replace(settings, kipla=kipla_config)
        logger = NullLogger()
        if args.record or args.spawn:
            from rompla.viz.rerun_logger import RerunLogger

            logger = RerunLogger("rompla-pendulum", save_path=args.record, spawn=args.spawn)
        try:
            kipla = rompla.learn_phase1(
                plant, task, settings=settings, seed=args.seed, logger=logger
            )
        finally:
            logger.close()
    summary = {k: v for k, v in kipla.summary().items() if k != "per_iteration"}
    print(summary)
    return summary


if __name__ == "__main__":
    main()
