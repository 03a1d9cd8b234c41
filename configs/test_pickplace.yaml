# CPU test mode of the pick-and-place task: 1 s primitives at 50 Hz (T = 50), 10 kernels,
# 4 physics substeps (5 ms); 2 sessions x 2 updates. Same scene and costs as pickplace_up.
# MJX physics (run.backend: mjx; tests/test_pickplace_native.py runs it in C MuJoCo).
name: test_pickplace
env: {name: pickplace, direction: up, duration: 1.0, dmp_dt: 0.02, substeps: 4, n_basis: 10}
learner: {n_trials: 5, strategy: sequence, reuse: none, n_reuse: 0, eliteness: 10.0, temperature: null, decay: 0.9, control_cost: 0.0}
exploration: {shape_noise: [10.0, 0.0], goal_noise: [0.02, 0.0]}
run: {n_updates: 2, n_sessions: 2, seed: 0, checkpoint_every: 1, out_dir: runs/test_pickplace, backend: mjx}
