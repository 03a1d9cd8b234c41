# CPU test mode of the grasp task: 50 Hz DMP (T = 200), 2 sessions x 2 updates, MJX physics
# (run.backend: mjx; tests/test_native_backend.py runs it in C MuJoCo); same scene,
# costs and PI² settings as grasp_x.yaml.
name: test_grasp
env: {name: grasp, axis: x, dmp_dt: 0.02, dmp_scaling: amplitude}
learner: {n_trials: 2, strategy: sequence, reuse: best, n_reuse: 2, decay: 0.85, control_cost: 1.0e-13}
exploration: {shape_noise: [30.0, 45.0, 90.0], goal_noise: [0.03, 0.07, 0.03]}
run: {n_updates: 2, n_sessions: 2, seed: 0, checkpoint_every: 1, out_dir: runs/test_grasp, backend: mjx}
