# Two primitives (0,0) -> g1 -> g2 with a terminal cost pulling g2's end to (2, 0):
# strategy 'goal' (paper Fig. 15 compares shape / goal / greedy / sequence = PI²SEQ).
name: two_primitives_goal
env:
  name: two_primitives
  # Eq. 2's (g - x0) factor, as in the paper: y starts and ends at 0, so only the goal noise
  # shapes it (none drops the factor)
  dmp_scaling: amplitude
learner:
  n_trials: 10
  strategy: goal
  reuse: none
  n_reuse: 0
  eliteness: 10.0
  temperature: null
  decay: 0.95
  control_cost: 0.0
exploration:
  shape_noise: [5.0]
  goal_noise: [0.1]
run:
  n_updates: 60
  n_sessions: 5
  seed: 0
  checkpoint_every: 10
  out_dir: runs/two_primitives_goal
