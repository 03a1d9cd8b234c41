# Grasping along x (paper Sec. IV) with 5 new exploratory motions per update instead of the
# paper's 2. Everything else is configs/grasp_x.yaml (the paper's settings): 2 best motions
# of the previous update reused (K = 7 x 5 positions = 35 trials per update), decay 0.85, the
# same noise and costs. Why K: with K = 2 a session can stop short of a goal that works (the
# expected cost is a staircase over the grasp goal; scripts/grasp_landscape.py), and more
# motions per update find the next step while the goal noise is still large.
name: grasp_x_k5
env:
  name: grasp
  axis: x
  # Eq. 2's (g - x0) factor, as in the paper: the palm's y and quaternion x, z start at their
  # goals, so only the goal noise shapes them (none drops the factor)
  dmp_scaling: amplitude
learner:
  n_trials: 5
  strategy: sequence
  reuse: best
  n_reuse: 2
  eliteness: 10.0
  temperature: null
  decay: 0.85
  control_cost: 1.0e-13
exploration:
  shape_noise: [30.0, 45.0, 90.0]
  goal_noise: [0.03, 0.07, 0.03]
run:
  n_updates: 10
  n_sessions: 3
  seed: 0
  checkpoint_every: 1
  out_dir: runs/grasp_x_k5
