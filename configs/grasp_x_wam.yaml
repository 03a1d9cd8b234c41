# Grasping under object-position uncertainty (paper Sec. IV), the hand on the WAM arm: bottle displaced by
# {-6, -4, 0, 4, 6} cm along x (the approach direction); every exploratory motion is run at
# all 5 positions and its cost is the mean (expected cost).
# PI² settings of the paper: 2 new exploratory motions x 5 positions per update plus the
# 2 best motions of the previous update (K = 20 trials), decay 0.85 of the exploration
# variance, 10 updates.
# Shape noise: the paper's 3 / 15 / 30 (position / quaternion / fingers) times 10 / 3 / 3.
# With our DMP (tau = 4 s) the paper's values move the palm path by ~1 mm and the fingers by
# ~0.07 rad; the factors give ~1 cm and ~0.2 rad, comparable to the goal noise (3 cm).
# Control cost: R = 1e-13 I per step (the paper's 1e-7 on our theta, which reaches ~5e3
# for the finger dims, would be ~7e3 per trial); 1e-13 makes it ~2% of the initial cost.
name: grasp_x_wam
env:
  name: grasp
  axis: x
  # the hand at the wrist of the WAM-like arm, driven by the paper's controller
  # (envs/arm_control.py; docs/physics.md); the rest as configs/grasp_x.yaml
  arm: wam
  # Eq. 2's (g - x0) factor, as in the paper: the palm's y and quaternion x, z start at their
  # goals, so only the goal noise shapes them (none drops the factor)
  dmp_scaling: amplitude
learner:
  n_trials: 2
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
  out_dir: runs/grasp_x_wam
