# Grasping along y (paper Sec. IV) with 20 new exploratory motions per update and a slower
# exploration decay (0.95 instead of 0.85): the y setting that reached 95 % at 50 sessions,
# 48 / 50 sessions (96 % [87-99 %]) lifting the bottle at all 5 positions after 10 updates in
# the trainer's batch (one H100), 48 / 50 in a second batch, 48 / 50 replayed in C MuJoCo,
# 49 / 50 at the 4 offsets in between (docs/results.md, "Grasping under uncertainty").
# 50 sessions cannot tell 96 % from 90 %: the interval reaches down to 87 %.
# Everything else is configs/grasp_y.yaml: 2 best motions of the previous update reused
# (22 motions x 5 positions = 110 trials per update, 3.1x grasp_y's 7 x 5 and 5.5x the
# paper's 4 x 5), the same noise and costs. Why: along y the hand must learn the lateral
# goal and the preshape together (scripts/grasp_landscape.py: most failing K = 5 sessions are
# not fixed by moving the goal forward), so more motions per update and exploration that stays large for longer (goal
# noise 3 cm x 0.95^10 = 1.8 cm at the end) both help: K = 10 with the same decay gave 46 / 50
# (configs/grasp_y_k10.yaml, 0.55x the rollouts), K = 10 with decay 0.95 and 5 cm goal noise
# 40 / 50.
name: grasp_y_k20
env:
  name: grasp
  axis: y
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
