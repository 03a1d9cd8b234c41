# Tiny via-point run for tests and smoke checks (a few seconds on CPU).
name: test_viapoint
env:
  name: viapoint
  n_basis: 5
  dt: 0.02
learner:
  n_trials: 5
  strategy: shape
  decay: 0.95
exploration:
  shape_noise: [20.0]
run:
  n_updates: 6
  n_sessions: 2
  seed: 0
  checkpoint_every: 2
  out_dir: runs/test_viapoint
