"""The pick-and-place demonstration on the WAM arm before any learning, in both directions:
is the tube placed in every session, and what the cost is made of.

Every session of a run starts from the same fitted initial policy, and pick-and-place has a
single context, so the trainer's noise-free evaluation before the first update is the same
trial once per session. This script runs that evaluation as the trainer does
(``task.native_rollout`` vmapped over the sessions: C MuJoCo, the trials of the batch shared
out over the worker processes) and prints, per direction, how many sessions place the tube
(``PickPlaceScene.placed``), whether the sessions' costs are identical, the terms of Eq. 26
(G, avoidance, acceleration, terminal) and the acceleration's share, and what the controller
did (largest palm tracking error, joint torques against their limits, the peak force from the
wrist on the hand beyond the hand's weight, the peak joint speeds of the reference).

    python scripts/arm_gate.py                       # configs/pickplace_up.yaml and _down.yaml, 50 sessions
    python scripts/arm_gate.py --sessions 5 env.substeps=3   # the paper's 300 Hz control rate

Exit status 0 when every session places the tube in both directions, else 1.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from pi2jax import config as config_lib  # noqa: E402

TERMS = ("cost_G", "cost_avoid", "cost_acc", "terminal")


def controller_figures(task) -> dict:
    """One replay of the demonstration in C MuJoCo with the controller's quantities read after
    every DMP step."""
    ids, scene = task.ids, task.scene
    if ids.arm != "wam":
        return {}
    b, da = ids.hand_body, ids.arm_dadr
    hand_bodies = [i for i in range(task.mj_model.nbody) if i == b or _descends(task.mj_model, i, b)]
    weight = float(sum(task.mj_model.body_mass[i] for i in hand_bodies)) * 9.81
    palm, tau, ud, wrist = [], [], [], []

    def on_step(m, d):
        mujoco.mj_rnePostConstraint(m, d)  # cfrc_int: the force of the wrist on the hand's subtree
        palm.append(d.xpos[b].copy())
        tau.append(d.qfrc_applied[da].copy())
        ud.append(d.userdata.copy())
        wrist.append(np.linalg.norm(d.cfrc_int[b, 3:] - np.array([0.0, 0.0, weight])))

    out = task.native_replay(task.initial_policy(), on_step=on_step)
    err = np.linalg.norm(np.array(palm) - out["trace"].target, axis=-1)
    tau = np.array(tau)
    return dict(track_max=float(err.max()), track_mean=float(err.mean()),
                tau_frac=np.abs(tau).max(axis=0) / ids.torque_limit,
                saturated_steps=int((np.abs(tau) >= 0.999 * ids.torque_limit).any(axis=1).sum()),
                wrist_force=float(np.max(wrist)), qd_ref=np.abs(np.array(ud)[:, 7:]).max(axis=0),
                steps=len(err), rate=1.0 / scene.config.timestep)


def _descends(m, body, ancestor) -> bool:
    while body > 0:
        body = int(m.body_parentid[body])
        if body == ancestor:
            return True
    return False


def gate(path: str, overrides: list[str], sessions: int) -> bool:
    exp = config_lib.build(config_lib.load(path, ["run.backend=native", *overrides]))
    task = exp.task
    pol = task.initial_policy()
    batch = jax.tree.map(lambda a: jnp.broadcast_to(a, (sessions,) + a.shape), pol)
    t0 = time.time()
    r = jax.jit(jax.vmap(task.native_rollout, in_axes=(0, None)))(batch, task.contexts[0, 0])
    m = jax.tree.map(np.asarray, r.metrics)
    elapsed = time.time() - t0
    task.native.close()
    placed = task.scene.placed(np, m)
    c = task.config
    print(f"{path} ({exp.config.name}; env.arm={c.arm}, control every physics step at {1 / c.timestep:.0f} Hz, "
          f"DMP at {1 / c.dmp_dt:.0f} Hz)")
    print(f"  sessions placing the tube: {int(placed.sum())} of {sessions}; costs identical across sessions: "
          f"{bool(np.all(m['cost_total'] == m['cost_total'][0]))} ({elapsed:.0f} s)")
    total = float(np.mean(m["cost_total"]))
    parts = ", ".join(f"{k} {np.mean(m[k]):.4f} ({np.mean(m[k]) / total:.0%})" for k in TERMS)
    print(f"  cost {total:.4f} = {parts}")
    print(f"  the largest term: {max(TERMS, key=lambda k: np.mean(m[k]))}; acceleration's share "
          f"{np.mean(m['cost_acc']) / total:.1%}; avoidance active in {np.mean(m['avoid_active_frac']):.0%} of DMP 2")
    f = controller_figures(task)
    if f:
        print(f"  controller: palm tracking error max {100 * f['track_max']:.1f} cm, mean {100 * f['track_mean']:.2f} cm; "
              f"peak |tau| / limit per joint {np.round(f['tau_frac'], 2).tolist()} (saturated at {f['saturated_steps']} "
              f"of {f['steps']} DMP steps); peak force of the wrist on the hand beyond its weight "
              f"{f['wrist_force']:.0f} N; peak reference joint speeds {np.round(f['qd_ref'], 1).tolist()} rad/s")
    return bool(placed.all())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sessions", type=int, default=50, help="sessions evaluated (default 50, the published runs')")
    ap.add_argument("--configs", nargs="+", default=[f"{REPO}/configs/pickplace_up.yaml",
                                                     f"{REPO}/configs/pickplace_down.yaml"])
    ap.add_argument("overrides", nargs="*", help="config overrides, e.g. env.substeps=3")
    a = ap.parse_args(argv)
    if a.sessions < 1:
        ap.error(f"--sessions must be >= 1, got {a.sessions}")
    ok = [gate(p, a.overrides, a.sessions) for p in a.configs]
    print("gate:", "passed" if all(ok) else "FAILED", "(the tube placed in every session, both directions)")
    return 0 if all(ok) else 1


if __name__ == "__main__":
    sys.exit(main())
