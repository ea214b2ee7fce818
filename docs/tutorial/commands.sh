# 1. Learn the robot of robot.xml on the task of task.toml, from scratch (seed 0).
rompla learn robot.xml --task task.toml --out runs/robot
# 2. The learned controller's success rate under a torque noise of 0.1 N m (20 episodes).
rompla eval runs/robot --noise 0.1
# 3. The run's figures as PNGs in runs/robot/ (needs the plot extra: pip install 'rompla[plot]').
rompla plot runs/robot
