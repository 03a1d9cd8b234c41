# Grasping along y (paper Sec. IV) with 20 new exploratory motions per update and a slower
# exploration decay (0.95 instead of 0.85). Everything else is configs/grasp_y.yaml: 2 best
# motions of the previous update reused (22 motions x 5 positions = 110 trials per update,
# 5.5x the paper's 4 x 5), the same noise and costs. Why: as configs/grasp_y_k10.yaml, with
# twice the new motions.
name: grasp_y_k20
env:
  name: grasp
  axis: y
  # Eq. 2's (g - x0) factor, as in the paper: the palm's y and quaternion x, z start at their
  # goals, so only the goal noise shapes them (none drops the factor)
  dmp_scaling: amplitude
learner:
  n_trials: 20
  strategy: sequence
  reuse: best
  n_reuse: 2
  eliteness: 10.0
  temperature: null
  decay: 0.95
  control_cost: 1.0e-13
exploration:
  shape_noise: [30.0, 45.0, 90.0]
  goal_noise: [0.03, 0.07, 0.03]
run:
  n_updates: 10
  n_sessions: 3
  seed: 0
  checkpoint_every: 1
  out_dir: runs/grasp_y_k20
