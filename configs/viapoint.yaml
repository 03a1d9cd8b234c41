# PI² shape learning on the 2-D via-point task (physics-free): the minimum-jerk line from
# (0, 0) to (1, 1) must pass through (0.5, 0.9) at t = 0.5 s.
name: viapoint
env:
  name: viapoint
learner:
  n_trials: 10
  strategy: shape
  reuse: none
  n_reuse: 0
  eliteness: 10.0
  temperature: null
  decay: 0.95
  control_cost: 0.0
exploration:
  shape_noise: [20.0]
  goal_noise: [0.0]
run:
  n_updates: 50
  n_sessions: 4
  seed: 0
  checkpoint_every: 5
  out_dir: runs/viapoint
