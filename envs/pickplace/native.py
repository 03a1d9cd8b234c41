"""The pick-and-place trial in C MuJoCo (``mujoco.mj_step``): a fast twin for tuning and checks.

Same scene, arm law, DMP closed loop, coupling term and costs as :meth:`PickPlaceTask.rollout`: the
DMP step, coupling and reach envelope are the task's own jitted :meth:`PickPlaceTask.control`
(called once per DMP step), only the physics and the contact test run in C MuJoCo / NumPy.
About 30x faster than MJX on a CPU. C MuJoCo and MJX use different mesh colliders, so
contacts (and borderline grasps) can differ slightly.

Also a small native learning loop (:func:`learn`) with the project's PI² learner, for
tuning the task before MJX training, and a CLI::

    python -m envs.pickplace.native --direction up --strategy sequence --sessions 2
    python -m envs.pickplace.native --assumptions   # the demonstrated policy under each switch
"""

from __future__ import annotations

import argparse
import functools
import json
from typing import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from .. import hand
from .env import HAND, HAND_QUAT, PickPlaceTask, Trace, make, tube_silhouette
from pi2jax import dmp, exploration, learner
from pi2jax.learner import Costs, Policy

__all__ = ["NativePickPlace", "learn", "assumption_table"]


class NativePickPlace:
    """C MuJoCo twin of a :class:`PickPlaceTask` (shares its config, model, arm and control law)."""

    def __init__(self, task: PickPlaceTask):
        self.task = task
        self.m = task.mj_model
        self.d = mujoco.MjData(self.m)
        self._control = jax.jit(task.control)
        self._sil = jax.jit(tube_silhouette)

    def reset(self):
        t = self.task
        hand.reset_native(self.m, self.d, t.ids, t.x_rest[:3], HAND_QUAT, t.x_rest[3:], t.tube_start)

    def simulate(self, policy: Policy, on_step: Callable | None = None) -> Trace:
        """One trial; its :class:`Trace` like :meth:`PickPlaceTask.simulate` (NumPy arrays).

        Args:
            policy: theta [2, D, B], goal [2, D].
            on_step: called as ``on_step(mj_model, mj_data)`` after every DMP step.
        """
        t, m, d, c = self.task, self.m, self.d, self.task.config
        n = t.dmp.n_steps
        policy = Policy(*(jnp.asarray(a, jnp.float32) for a in policy))
        self.reset()
        state = dmp.init_state(t.dmp, jnp.asarray(t.x_rest, jnp.float32), policy.goal[0])
        q0 = t.tube_pose(d).copy()
        rows, ok, term, prev = [], True, 0.0, np.asarray(t.x_rest[:3], float)
        for i in range(2 * n):
            p, j = i // n, i % n
            state, x, target, acc, avoid, dist = self._control(
                p, j, policy, state, jnp.asarray(t.tube_pose(d), jnp.float32))
            x, target, avoid = np.asarray(x, float), np.asarray(target, float), np.asarray(avoid, float)
            cmd = hand.native_command(target, HAND_QUAT, (target - prev) / c.dmp_dt, x[HAND])
            hand.step_native(m, d, t.ids, t.arm, cmd, c.substeps)
            prev = target
            f = hand.finger_contacts_native(d, t.ids, c.contact_dist)
            held = f[2] * max(f[0], f[1])
            ok &= bool(np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)))
            if p == 1 and j == t.release_index:
                term = abs(float(self._sil(jnp.asarray(t.tube_pose(d)))[2]) - t.target_top)
            cost, g = t.step_cost(p, j, held, float(acc), float(np.linalg.norm(avoid)))
            rows.append((cost, g, x, target, t.tube_pose(d).copy(), avoid, float(dist), float(acc), held))
            if on_step is not None:
                on_step(m, d)
            if not ok:
                break
        cols = [np.asarray(v, float) for v in zip(*rows)]
        if not ok:  # pad a blown-up trial to full length
            cols = [np.concatenate([v, np.repeat(v[-1:] * np.nan, 2 * n - len(v), 0)]) for v in cols]
        moved = np.linalg.norm(np.nan_to_num(cols[4][-1, :3] - q0[:3], nan=1e6))
        return Trace(*cols, ok=np.bool_(ok and moved < c.blowup_dist), terminal=np.float64(term))

    def rollout(self, policy: Policy, on_step: Callable | None = None):
        """(Rollout (immediate [2, T], terminal [2], metrics) as NumPy, :class:`Trace`) of one trial."""
        tr = self.simulate(policy, on_step)
        r = self.task.costs_from_trace(Trace(*(jnp.asarray(v) for v in tr)), policy)
        return jax.tree.map(np.asarray, r), tr


def learn(task: PickPlaceTask, strategy: str = "sequence", n_updates: int = 12, n_trials: int = 5,
          shape_noise: float = 1.0, goal_noise: float = 0.02, seed: int = 0, decay: float = 0.9,
          eliteness: float = 10.0, verbose: bool = True) -> dict:
    """One PI² / PI²SEQ learning session with native rollouts (Sec. V-B settings).

    Returns:
        dict with per-update lists: ``cost`` (noise-free evaluation before each update and
        after the last), ``F1``, ``F2``, ``min_y2``, and the final ``policy``.
    """
    sim = NativePickPlace(task)
    cfg = learner.LearnerConfig(dmp=task.dmp, n_primitives=2, n_trials=n_trials, strategy=strategy,
                                eliteness=eliteness, decay=decay)
    sizes = task.noise_groups
    noise = exploration.Noise(
        shape=jnp.asarray(np.tile(exploration.group_noise([shape_noise, 0.0], sizes), (2, 1)), jnp.float32),
        goal=jnp.asarray(np.tile(exploration.group_noise([goal_noise, 0.0], sizes), (2, 1)), jnp.float32))
    pol0 = task.initial_policy()
    state = learner.init(jax.random.PRNGKey(seed), pol0, noise, cfg)
    ask = jax.jit(functools.partial(learner.ask, cfg=cfg))
    tell = jax.jit(functools.partial(learner.tell, cfg=cfg))
    hist = {k: [] for k in ("cost", "F1", "F2", "min_y2", "terminal", "cost_avoid", "cost_G")}

    def evaluate(pol):
        r, _ = sim.rollout(pol)
        hist["cost"].append(float(r.metrics["cost_total"]))
        for k in ("F1", "F2", "min_y2", "terminal", "cost_avoid", "cost_G"):
            hist[k].append(float(r.metrics[k]))

    for u in range(n_updates):
        evaluate(state.policy)
        if verbose:
            print(f"[{strategy} s{seed}] update {u:2d} cost {hist['cost'][-1]:.4f} "
                  f"avoid {hist['cost_avoid'][-1]:.4f} G {hist['cost_G'][-1]:.3f} term {hist['terminal'][-1]:.4f} "
                  f"F1 {hist['F1'][-1]:+.4f} F2 {hist['F2'][-1]:+.4f} miny {hist['min_y2'][-1]:+.4f}", flush=True)
        samples, state = ask(state)
        imm, term = [], []
        for k in range(n_trials):
            r, _ = sim.rollout(jax.tree.map(lambda a: a[k], samples.policy))
            imm.append(r.immediate)
            term.append(r.terminal)
        state = tell(state, samples, Costs(immediate=jnp.asarray(np.stack(imm)), terminal=jnp.asarray(np.stack(term))))
    evaluate(state.policy)
    if verbose:
        print(f"[{strategy} s{seed}] final     cost {hist['cost'][-1]:.4f} F1 {hist['F1'][-1]:+.4f} "
              f"F2 {hist['F2'][-1]:+.4f} miny {hist['min_y2'][-1]:+.4f}", flush=True)
    hist["policy"] = jax.tree.map(np.asarray, state.policy)
    return hist


ASSUMPTIONS = {  # README row -> env switches
    "defaults (no reach limit, no (g - x0))": {},
    "reach limit [1.01, 2.01] m": {"reach_limit": True},
    "with the (g - x0) factor of Eq. 2": {"amplitude_factor": True},
}


def assumption_table() -> str:
    """The demonstrated (initial) policy replayed in the twin, up and down, under each of the
    pick-and-place assumption switches: total cost (Eq. 26), terminal cost and whether the tube
    was placed (a Markdown table, as in the README)."""
    rows = ["| | up: total (terminal, placed) | down: total (terminal, placed) |", "|---|---|---|"]
    for label, switches in ASSUMPTIONS.items():
        cells = []
        for direction in ("up", "down"):
            task = make({"direction": direction, **switches})
            r = task.native_replay(task.initial_policy())
            cells.append(f"{r['cost_total']:.3f} ({r['terminal']:.3f}, {'placed' if r['placed'] else 'not placed'})")
        rows.append(f"| {label} | {cells[0]} | {cells[1]} |")
    return "\n".join(rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--direction", default="up", choices=("up", "down"))
    ap.add_argument("--strategy", default="sequence")
    ap.add_argument("--sessions", type=int, default=1)
    ap.add_argument("--updates", type=int, default=12)
    ap.add_argument("--shape-noise", type=float, default=1.0)
    ap.add_argument("--goal-noise", type=float, default=0.02)
    ap.add_argument("--out", default=None, help="write the histories as JSON here")
    ap.add_argument("--assumptions", action="store_true",
                    help="print the demonstrated policy's costs under each assumption switch and exit")
    a = ap.parse_args(argv)
    if a.assumptions:
        print(assumption_table())
        return
    task = make({"direction": a.direction})
    runs = [learn(task, a.strategy, a.updates, shape_noise=a.shape_noise, goal_noise=a.goal_noise, seed=s)
            for s in range(a.sessions)]
    if a.out:
        with open(a.out, "w") as f:
            json.dump([{k: v for k, v in r.items() if k != "policy"} for r in runs], f)


if __name__ == "__main__":
    main()
