# Grasping along y (paper Sec. IV) with 10 new exploratory motions per update and a slower
# exploration decay (0.95 instead of 0.85): at 50 sessions, 46 / 50 sessions (92 % [81-97 %])
# lifting the bottle at all 5 positions after 10 updates, 45 / 50 in a second batch, 47 / 50
# in C MuJoCo, 49 / 50 at the 4 offsets in between (docs/results.md, "Grasping under uncertainty").
# Its interval contains 95 % but its point estimate is below; K = 20 with the same decay
# (configs/grasp_y_k20.yaml, 48 / 50) reached it at 1.8x the rollouts. Everything else is
# configs/grasp_y.yaml: 2 best motions of the previous update reused (12 motions x 5
# positions = 60 trials per update), the same noise and costs.
# Why: along y the hand must learn the lateral goal and the preshape together
# (scripts/grasp_landscape.py: most failing K = 5 sessions are not fixed by moving the goal
# forward), so more motions per update and exploration that stays large for longer
# (goal noise 3 cm x 0.95^10 = 1.8 cm at the end) both help; K = 10 alone reached 39 / 50
# at update 9, K = 10 with 5 cm goal noise 42 / 50 after 10 updates.
name: grasp_y_k10
env:
  name: grasp
  axis: y
learner:
  n_trials: 10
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
  out_dir: runs/grasp_y_k10
