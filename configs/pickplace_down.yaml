# Pick-and-place (paper Sec. V): transport the tube from the centre shelf down to shelf2
# with PI²SEQ (learner.strategy=greedy | shape | goal on the command line for Fig. 15).
# Paper settings: K = 5, gamma = 0.9, 12 updates (60 trials), goal noise 0.02 gamma^u, and
# the low-cost trials of the previous update reused (Sec. IV-D a: "In the experiments in this
# article, we have reused low-cost trials"; how many is not stated: the 5 best, as many as new).
# Shape noise: the paper's 1.0 moves our DMP's path by only ~1 mm rms (theta is the
# unscaled forcing term here, envs/pickplace/env.py); 10.0 gives ~9 mm rms (max ~4.5 cm), about
# half the goal noise, so the shape (F3) can adapt within 12 updates. Factor 10, documented.
name: pickplace_down_sequence
# Assumption switches (docs/physics.md): env.reach_limit=true limits the arm's vertical reach to
# [1.01, 2.01] m (not in the paper); env.dmp_scaling=amplitude uses Eq. 2's (g - x0) factor as the paper
# writes it (env.amplitude_factor=true is the same switch). run.backend=native: C MuJoCo on the host's cores.
env: {name: pickplace, direction: down, arm: wam, reach_limit: false, dmp_scaling: none}
learner: {n_trials: 5, strategy: sequence, reuse: best, n_reuse: 5, eliteness: 10.0, temperature: null, decay: 0.9, control_cost: 0.0}
exploration: {shape_noise: [10.0, 0.0], goal_noise: [0.02, 0.0]}   # per noise group (3 position dims, 4 hand dims)
run: {n_updates: 12, n_sessions: 5, seed: 0, checkpoint_every: 4, out_dir: runs/pickplace_down_sequence}
