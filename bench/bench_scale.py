"""Throughput of the full training step against the bare simulator, swept over the batch.

For each task and each number of sessions S (batch N = S x (K + 1) x C trials per update: the
K new exploratory motions and the noise-free evaluation, in every context), times

* train:  the trainer's jitted calls (``pi2jax.batch.batched``). With ``run.evaluation=
          separate`` (the default) a step is ``update`` (ask, DMP, physics, costs, expected
          costs, tell) then ``evaluate`` (the noise-free rollout of every session: the
          learning curve), each timed on its own, so the profile of one training step is
          printed beside its total; with ``fused`` it is one ``update_evaluating`` call that
          simulates the K motions and the noise-free policy in one batch (one scan);
* bare:   a jitted ``lax.scan`` over the DMP steps of ``vmap`` of the task's own physics step
          (the arm's bounded wrench, the finger servos, ``substeps`` ``mjx.step``) replaying the
          commands of the same N trials (the sampled motions' DMP trajectories and lift, or for
          pick-and-place the closed-loop commands recorded in ``task.simulate``): the same
          contacts as training, without the DMP, costs, contact metrics or learner;
* native: C MuJoCo ``mujoco.rollout`` of the same model and N trials on all host cores,
          replaying the finger controls and the arm's wrench recorded per DMP step in the bare
          replay (open loop, held for the substeps). The arm is a feedback law that
          ``mujoco.rollout`` cannot run, so without its feedback the native hand drifts from
          the path (at a coarse test-mode time step it blows up, which MuJoCo reports and
          resets): this figure is a throughput reference of the same model and batch, not the
          same contacts,

and prints physics steps/s, trials/s, updates/s, compile time, peak device memory, and the
ratios train / bare (target >= 0.9 on a GPU) and train / native (target >= 10 on a GPU), for
both evaluation modes (``--modes``).
The sweep stops early once throughput stops rising (< 5 % gain) or a step exceeds
``--max-seconds``.

Usage:
    python bench/bench_scale.py --set env.dmp_dt=0.04                # a quick CPU check
    python bench/bench_scale.py --tasks grasp pickplace --sessions 16 64 256 1024   # a GPU
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from pi2jax import xla_flags  # noqa: E402  (the XLA flags pi2jax recommends, set before JAX starts)

xla_flags.apply()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import rollout as mj_rollout  # noqa: E402

from pi2jax import batch, learner  # noqa: E402
from pi2jax import config as config_lib  # noqa: E402

CONFIGS = {"grasp": "configs/grasp_x.yaml", "pickplace": "configs/pickplace_up.yaml"}


def peak_memory_gb() -> float:
    stats = jax.devices()[0].memory_stats() or {}
    return stats.get("peak_bytes_in_use", 0) / 2**30


def trial_policies(states, cfg) -> tuple:
    """The N = S x (K + 1) policies one training step simulates (per context): each session's
    K sampled motions and its noise-free policy. Returns a Policy with leading axis [N]."""
    samples, _ = jax.vmap(lambda s: learner.ask(s, cfg))(states)  # policy [S, K, ...]
    both = jax.tree.map(lambda k, m: jnp.concatenate([k, m[:, None]], axis=1), samples.policy, states.policy)
    return jax.tree.map(lambda a: a.reshape((-1,) + a.shape[2:]), both)


def commands(task, policy, context):
    """Per-DMP-step physics-step arguments of one trial (leading axis: steps)."""
    if task.name == "grasp":
        traj = task.trajectory(policy)
        pos, vel = task.lift_commands(traj.x[-1])
        x = jnp.concatenate([traj.x, jnp.broadcast_to(traj.x[-1], (pos.shape[0],) + traj.x.shape[1:]).at[:, :3].set(pos)])
        return (x, jnp.concatenate([traj.xd[:, :3], vel]))
    tr = task.simulate(policy, context)
    prev = jnp.concatenate([tr.target[:1], tr.target[:-1]])
    return (tr.target, (tr.target - prev) / task.config.dmp_dt, tr.x[:, 3:7])


def replay(task, record: bool = False):
    """jit: (d [N], commands [N, steps, ...]) -> qpos [N, nq] (or, with ``record``, the
    per-step ctrl [N, steps, nu] and xfrc_applied [N, steps, nbody, 6] as well)."""
    step = jax.vmap(task.physics_step)

    def body(d, cmd):
        d = step(d, *cmd)
        return d, ((d.ctrl, d.xfrc_applied) if record else None)

    @jax.jit
    def run(d, cmds):
        d, rec = jax.lax.scan(body, d, jax.tree.map(lambda a: jnp.swapaxes(a, 0, 1), cmds))
        return (d.qpos, jax.tree.map(lambda a: jnp.swapaxes(a, 0, 1), rec)) if record else d.qpos

    return run


def compiled(fn, *args):
    """(ahead-of-time compiled ``fn`` for these arguments, compile seconds)."""
    t = time.perf_counter()
    out = fn.lower(*args).compile()
    return out, time.perf_counter() - t


def best(fn, *args, repeats: int) -> float:
    """Best of ``repeats`` calls after one warm-up call, seconds."""
    jax.block_until_ready(fn(*args))
    out = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        out = min(out, time.perf_counter() - t)
    return out


@contextlib.contextmanager
def timing_lock(path: str | None):
    """Exclusive use of the device while timing: points run as parallel processes compile at
    the same time, then take turns for the timed calls (``--lock``)."""
    if path is None:
        yield
        return
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def bench_native(task, d0, ctrl: np.ndarray, xfrc: np.ndarray) -> float:
    """Seconds for the N trials in ``mujoco.rollout`` on all cores, open-loop ctrl + wrench."""
    m = task.mj_model
    n, steps = ctrl.shape[:2]
    sub = task.config.substeps
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    init = np.zeros((n, mujoco.mj_stateSize(m, spec)))
    d = mujoco.MjData(m)
    qpos, qvel = np.asarray(d0.qpos), np.asarray(d0.qvel)
    for i in range(n):
        d.qpos[:], d.qvel[:] = qpos[i], qvel[i]
        mujoco.mj_forward(m, d)
        mujoco.mj_getState(m, d, init[i], spec)
    cspec = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
    control = np.concatenate([ctrl, xfrc.reshape(n, steps, -1)], axis=-1)
    control = np.repeat(control, sub, axis=1)  # held for the substeps of each DMP step
    nthread = os.cpu_count() or 1
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    mj_rollout.rollout(m, datas, init[:1], control[:1, :10], control_spec=cspec)  # warm up
    t = time.perf_counter()
    mj_rollout.rollout(m, datas, init, control, control_spec=cspec)
    return time.perf_counter() - t


def measure(name: str, s: int, a) -> dict:
    """One sweep point: compile everything (in parallel with other processes), then time it
    holding ``--lock``."""
    exp = config_lib.build(config_lib.load(CONFIGS[name], [f"run.n_sessions={s}", *a.set]))
    task, cfg = exp.task, exp.learner
    c = int(task.contexts.shape[0])
    n = s * (cfg.n_trials + 1) * c
    fns = batch.batched(task, cfg, exp.policy, exp.noise, s)
    states = jax.block_until_ready(fns.init(0))
    progs, compile_s = {}, {}
    want = {"separate": ("update", "evaluate"), "fused": ("update_evaluating",)}
    for mode in a.modes:
        for fn in want[mode]:
            progs[fn], compile_s[fn] = compiled(getattr(fns, fn), states)
    pols = trial_policies(states, cfg)  # [S (K + 1)]
    pols = jax.tree.map(lambda x: jnp.repeat(x, c, axis=0), pols)  # [N]: every policy in every context
    ctx = jnp.tile(task.contexts, (s * (cfg.n_trials + 1), 1))
    cmds_jit = jax.jit(jax.vmap(lambda p, x: commands(task, p, x)))
    cmds_fn, _ = compiled(cmds_jit, pols, ctx)  # not a training cost: untimed
    d0 = jax.block_until_ready(jax.jit(jax.vmap(task.reset))(ctx))
    cmd_shapes = jax.eval_shape(cmds_jit, pols, ctx)
    bare, compile_s["bare"] = compiled(replay(task), d0, cmd_shapes)
    rec = None if a.no_native else compiled(replay(task, record=True), d0, cmd_shapes)[0]
    with timing_lock(a.lock):
        t = {fn: best(prog, states, repeats=a.repeats) for fn, prog in progs.items()}
        cmds = jax.block_until_ready(cmds_fn(pols, ctx))
        t_bare = best(bare, d0, cmds, repeats=a.repeats)
        mem = peak_memory_gb()
        if rec is not None:
            _, (ctrl, xfrc) = rec(d0, cmds)
            ctrl, xfrc = np.asarray(ctrl, float), np.asarray(xfrc, float)
    if rec is not None and a.wait_for:  # C MuJoCo on all cores: only once the others are done
        while not os.path.exists(a.wait_for):
            time.sleep(1.0)
    t_nat = np.nan if rec is None else bench_native(task, jax.device_get(d0), ctrl, xfrc)
    n_phys = int(jax.tree.leaves(cmds)[0].shape[1]) * task.config.substeps
    t_sep = t.get("update", np.nan) + t.get("evaluate", np.nan)
    t_fu = t.get("update_evaluating", np.nan)
    step_s = float(np.nanmin([t_sep, t_fu]))
    sps = n * n_phys / step_s
    return dict(task=name, S=s, batch=n, step_s=step_s, update_s=t.get("update", np.nan),
                eval_s=t.get("evaluate", np.nan), fused_s=t_fu,
                compile_s=compile_s.get("update", np.nan) + compile_s.get("evaluate", np.nan),
                compile_fused_s=compile_s.get("update_evaluating", np.nan), compile_bare_s=compile_s["bare"],
                steps_s=sps, trials_s=n / step_s, updates_s=1 / step_s, bare_steps_s=n * n_phys / t_bare,
                native_steps_s=n * n_phys / t_nat, mem_gb=mem,
                sep_ratio=t_bare / t_sep, fused_ratio=t_bare / t_fu,
                device=jax.devices()[0].device_kind, cores=os.cpu_count())


def print_table(rows: list[dict]) -> None:
    """The sweep as a Markdown table. train/native uses, per task, the best native figure
    among the rows (C MuJoCo's throughput on all cores hardly depends on the batch once it
    fills them)."""
    native = {}
    for r in rows:
        if np.isfinite(r["native_steps_s"]):
            native[r["task"]] = max(native.get(r["task"], 0.0), r["native_steps_s"])
    print("Best mode per point; train/bare per mode (separate | fused); native: best row of the task.")
    print("| task | S | batch (trials) | s/step separate (update + evaluate) | s/step fused | updates/s | trials/s "
          "| physics steps/s | bare replay steps/s | train/bare (sep \\| fused) | native steps/s (all cores) "
          "| train/native | compile s (sep \\| fused) | peak mem GB |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: (r["task"], r["S"])):
        nat = native.get(r["task"], np.nan)
        print(f"| {r['task']} | {r['S']} | {r['batch']} | {r['update_s'] + r['eval_s']:.3f} ({r['update_s']:.3f} + "
              f"{r['eval_s']:.3f}) | {r['fused_s']:.3f} | {r['updates_s']:.2f} | "
              f"{r['trials_s']:.0f} | {r['steps_s']:.3g} | {r['bare_steps_s']:.3g} | "
              f"{r['sep_ratio']:.2f} \\| {r['fused_ratio']:.2f} | {nat:.3g} | "
              f"{r['steps_s'] / nat:.2f} | {r['compile_s']:.1f} \\| {r['compile_fused_s']:.1f} | "
              f"{r['mem_gb']:.2f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=["grasp"], choices=sorted(CONFIGS))
    ap.add_argument("--sessions", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--max-seconds", type=float, default=120.0, help="stop the sweep past this step time")
    ap.add_argument("--no-native", action="store_true")
    ap.add_argument("--modes", nargs="+", default=["separate", "fused"], choices=["separate", "fused"],
                    help="evaluation modes to time (run.evaluation)")
    ap.add_argument("--lock", help="hold this file's lock while timing (points run as parallel processes)")
    ap.add_argument("--json", help="append each point's figures to this file (JSON lines)")
    ap.add_argument("--wait-for", help="time C MuJoCo only once this file exists (the other points are done)")
    ap.add_argument("--table", nargs="+", help="print the table of these --json files and exit")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="config overrides for every task, e.g. env.dmp_dt=0.04 for a quick CPU check")
    a = ap.parse_args(argv)
    if a.table:
        rows = [json.loads(line) for path in a.table for line in open(path) if line.strip()]
        print_table(rows)
        return 0
    dev = jax.devices()[0]
    print(f"device: {dev.device_kind} ({dev.platform}) x{len(jax.devices())}; host cores: {os.cpu_count()}")
    rows = []
    for name in a.tasks:
        last = 0.0
        for s in a.sessions:
            row = measure(name, s, a)
            rows.append(row)
            if a.json:
                with open(a.json, "a") as f:
                    f.write(json.dumps(row) + "\n")
            print(f"{name:>9} S={s:<5} batch={row['batch']:<7} separate {row['update_s'] + row['eval_s']:8.3f} s "
                  f"(update {row['update_s']:.3f} + evaluate {row['eval_s']:.3f}; compile {row['compile_s']:6.1f} s)  "
                  f"fused {row['fused_s']:8.3f} s (compile {row['compile_fused_s']:6.1f} s)  "
                  f"best {row['steps_s']:12.0f} steps/s  bare {row['bare_steps_s']:12.0f}  "
                  f"native {row['native_steps_s']:10.0f}", flush=True)
            if row["step_s"] > a.max_seconds or (last and row["steps_s"] < 1.05 * last):
                break
            last = row["steps_s"]
    print()
    print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
