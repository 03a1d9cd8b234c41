#!/usr/bin/env python
"""The GPU path measured: where one update's time goes, MJX's Warp implementation against
its JAX one, and what the solver options cost. Runs on a CPU too (small sizes, to check it).

Subcommands (each prints a Markdown table last; ``--json FILE`` appends its rows):

* ``profile``: per task at ``--sessions`` S, the programs of one training step (``update``,
  ``evaluate``; ``--programs``): trace + lower seconds, compile seconds, run seconds, XLA's
  cost analysis (flops, bytes accessed); then the split of one update: the bare physics
  (the task's physics step replaying the same trials' commands, ``bench_scale.py``'s replay),
  within it one ``mjx.step`` by stage (kinematics to the mass matrix factor, collision,
  constraint rows, velocity / actuation / smooth acceleration, the constraint solver, the
  integrator: each stage jitted alone over the batch in mid-trial states, times the
  physics steps of a trial), the DMP integration of the trials, and the learner (ask + tell).
* ``warp``: the same N trials (every session's K samples and its noise-free policy in every
  context) simulated by the task with ``env.impl=jax`` and ``env.impl=warp`` (each CUDA graph
  mode of ``--warp-graph``, ``env.warp_graph``): compile seconds, the first call (Warp builds
  its kernels), run seconds, physics steps/s, and how far costs and metrics agree.
* ``solver``: the grasp rollout of a fixed set of N trials under solver variants
  (iterations, line-search iterations, substeps, elliptic cone, sparse / dense Jacobian):
  compile seconds, physics steps/s, and the agreement of each variant's costs with the
  config's settings and with a tight reference (``--reference``).

Timed parts take turns through ``--lock FILE`` when several of these run as parallel
processes (their compilations overlap; compile seconds then include that contention).

    python bench/bench_gpu.py profile --tasks grasp pickplace --sessions 50
    python bench/bench_gpu.py warp --tasks grasp pickplace --sessions 50
    python bench/bench_gpu.py solver --sessions 16
    JAX_PLATFORMS=cpu python bench/bench_gpu.py profile --sessions 1 --set env.dmp_dt=0.05   # a CPU check
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import traceback

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from pi2jax import xla_flags  # noqa: E402  (the XLA flags pi2jax recommends, set before JAX starts)

xla_flags.apply()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import mjx  # noqa: E402

from bench_scale import CONFIGS, best, commands, timing_lock, trial_policies  # noqa: E402

from pi2jax import batch, learner  # noqa: E402
from pi2jax import config as config_lib  # noqa: E402
from pi2jax import tasks as tasks_lib  # noqa: E402
from pi2jax.learner import Costs  # noqa: E402


# ---------------------------------------------------------------------------- helpers

def device_name() -> str:
    d = jax.devices()[0]
    return f"{d.device_kind} ({d.platform})"


def build(name: str, sessions: int, sets) -> config_lib.Experiment:
    return config_lib.build(config_lib.load(CONFIGS[name], [f"run.n_sessions={sessions}", "run.backend=mjx", *sets]))


def compiled(fn, *args):
    """(compiled program, trace + lower seconds, compile seconds)."""
    t = time.perf_counter()
    low = fn.lower(*args)
    t1 = time.perf_counter()
    out = low.compile()
    return out, t1 - t, time.perf_counter() - t1


def cost_analysis(prog) -> tuple[float, float]:
    """(flops, bytes accessed) of a compiled program, NaN where XLA gives none."""
    try:
        ca = prog.cost_analysis()
    except Exception:  # noqa: BLE001 - not every backend offers it
        return np.nan, np.nan
    if isinstance(ca, (list, tuple)):
        ca = ca[0] if ca else {}
    ca = ca or {}
    return float(ca.get("flops", np.nan)), float(ca.get("bytes accessed", np.nan))


def trials(exp, sessions: int):
    """The N = S (K + 1) C trials of one fused training step from the initial states (seed
    0): each session's K samples and its noise-free policy, each in every context.
    Returns (policies [N], contexts [N, ...])."""
    task, cfg = exp.task, exp.learner
    fns = batch.batched(task, cfg, exp.policy, exp.noise, sessions)
    states = fns.init(0)
    c = int(task.contexts.shape[0])
    pols = trial_policies(states, cfg)
    pols = jax.tree.map(lambda x: jnp.repeat(x, c, axis=0), pols)
    ctx = jnp.tile(task.contexts, (sessions * (cfg.n_trials + 1), 1))
    return pols, ctx


def phys_steps(task, n_dmp_steps: int) -> int:
    return n_dmp_steps * task.config.substeps


def emit(rows: list[dict], path: str | None) -> None:
    if path:
        with open(path, "a") as f:
            for r in rows:
                f.write(json.dumps(r, default=float) + "\n")


def table(head: list[str], rows: list[list]) -> None:
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(str(x) for x in r) + " |")


def fmt(x, spec=".3g") -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, spec)


# ---------------------------------------------------------------------------- profile

def mjx_stages():
    """One ``mjx.step`` (JAX implementation) as six stages, each ``(m, d) -> d``."""
    from mujoco.mjx._src import collision_driver, constraint, sensor, smooth, solver
    from mujoco.mjx._src import forward as fwd
    from mujoco.mjx._src.types import IntegratorType

    def kinematics(m, d):
        for f in (smooth.kinematics, smooth.com_pos, smooth.camlight, smooth.tendon, smooth.crb,
                  smooth.tendon_armature, smooth.factor_m):
            d = f(m, d)
        return d

    def dynamics(m, d):
        d = smooth.transmission(m, d)
        d = sensor.sensor_pos(m, d)
        d = fwd.fwd_velocity(m, d)
        d = sensor.sensor_vel(m, d)
        d = fwd.fwd_actuation(m, d)
        return fwd.fwd_acceleration(m, d)

    def solve(m, d):
        if d._impl.efc_J.size == 0:
            return d.replace(qacc=d.qacc_smooth)
        return sensor.sensor_acc(m, solver.solve(m, d))

    def integrate(m, d):
        if m.opt.integrator == IntegratorType.EULER:
            return fwd.euler(m, d)
        if m.opt.integrator == IntegratorType.IMPLICITFAST:
            return fwd.implicit(m, d)
        return fwd.rungekutta4(m, d)

    return (("kinematics, mass matrix", kinematics), ("collision", collision_driver.collision),
            ("constraint rows", constraint.make_constraint), ("velocity, actuation, smooth acc.", dynamics),
            ("constraint solver", solve), ("integrator", integrate))


def advance_fn(task):
    """jit: (d [N], commands [N, steps, ...]) -> d after those steps (the task's physics step)."""
    step = jax.vmap(task.physics_step)

    @jax.jit
    def run(d, cmds):
        d, _ = jax.lax.scan(lambda dd, c: (step(dd, *c), None), d, jax.tree.map(lambda a: jnp.swapaxes(a, 0, 1), cmds))
        return d

    return run


def profile(name: str, a) -> dict:
    exp = build(name, a.sessions, a.set)
    task, cfg, s = exp.task, exp.learner, a.sessions
    c = int(task.contexts.shape[0])
    k = cfg.n_trials
    fns = batch.batched(task, cfg, exp.policy, exp.noise, s)
    states = jax.block_until_ready(fns.init(0))
    progs = {}
    out = dict(kind="profile", task=name, S=s, K=k, C=c, device=device_name(), cores=os.cpu_count())
    for p in a.programs:
        prog, lo, co = compiled(fns.programs[p], states, fns.contexts, fns.params)
        fl, by = cost_analysis(prog)
        progs[p] = prog
        out[p] = dict(lower_s=lo, compile_s=co, flops=fl, bytes=by)
        print(f"{name}: {p} traced + lowered in {lo:.1f} s, compiled in {co:.1f} s", flush=True)
    # the update's N = S K C trials, in mid-trial states for the stage timing
    pols, ctx = trials(exp, s)
    n = s * k * c
    pols, ctx = jax.tree.map(lambda x: x[:n], pols), ctx[:n]
    cmds = jax.block_until_ready(jax.jit(jax.vmap(lambda p, x: commands(task, p, x)))(pols, ctx))
    n_dmp = int(jax.tree.leaves(cmds)[0].shape[1])
    d0 = jax.block_until_ready(jax.jit(jax.vmap(task.reset))(ctx))
    adv = advance_fn(task)
    bare, _, bare_co = compiled(adv, d0, cmds)
    half = jax.tree.map(lambda x: x[:, : n_dmp // 2], cmds)
    d_mid = jax.block_until_ready(adv(d0, half))
    m = task.mjx_model
    stage_fns = [(label, jax.jit(jax.vmap(lambda dd, f=f: f(m, dd)))) for label, f in mjx_stages()]
    whole = jax.jit(jax.vmap(lambda dd: mjx.step(m, dd)))
    learn = jax.jit(jax.vmap(lambda st, co: learner.tell(st, learner.ask(st, cfg)[0], co, cfg)))
    key = jax.random.key(1)
    t_len = cfg.dmp.n_steps
    costs = Costs(immediate=jax.random.uniform(key, (s, k, exp.task.n_primitives, t_len)),
                  terminal=jax.random.uniform(jax.random.fold_in(key, 1), (s, k, exp.task.n_primitives)))
    trajectory = tasks_lib.capabilities(task).trajectory
    dmp_fn = jax.jit(jax.vmap(trajectory)) if trajectory is not None else None
    with timing_lock(a.lock):
        for p, prog in progs.items():
            out[p]["run_s"] = best(prog, states, fns.contexts, fns.params, repeats=a.repeats)
        out["bare_s"] = best(bare, d0, cmds, repeats=a.repeats)
        stages, dd = [], d_mid
        for label, f in stage_fns:
            t = best(f, dd, repeats=max(a.repeats, 5))
            stages.append((label, t))
            dd = f(dd)
        out["stages"] = stages
        out["step_s"] = best(whole, d_mid, repeats=max(a.repeats, 5))
        out["learner_s"] = best(learn, states, costs, repeats=a.repeats)
        out["dmp_s"] = best(dmp_fn, pols, repeats=a.repeats) if dmp_fn is not None else np.nan
    out.update(trials=n, phys_steps=phys_steps(task, n_dmp), bare_compile_s=bare_co)
    print(f"{name}: update {out.get('update', {}).get('run_s', np.nan):.3f} s, bare physics {out['bare_s']:.3f} s, "
          f"one mjx.step {out['step_s'] * 1e3:.2f} ms, learner {out['learner_s'] * 1e3:.2f} ms", flush=True)
    return out


def print_profile(rows: list[dict]) -> None:
    print(f"\nPrograms of one training step ({rows[0]['device']}):")
    head = ["task", "S", "program", "trials", "trace + lower s", "compile s", "run s", "GFLOP", "GB accessed"]
    body = []
    for r in rows:
        for p in ("update", "evaluate", "update_evaluating"):
            if p in r:
                q = r[p]
                t = {"update": r["S"] * r["K"] * r["C"], "evaluate": r["S"] * r["C"],
                     "update_evaluating": r["S"] * (r["K"] + 1) * r["C"]}[p]
                body.append([r["task"], r["S"], p, t, fmt(q["lower_s"], ".1f"), fmt(q["compile_s"], ".1f"),
                             fmt(q.get("run_s"), ".3f"), fmt(q["flops"] / 1e9, ".1f"), fmt(q["bytes"] / 1e9, ".1f")])
    table(head, body)
    print("\nWhere one update's run time goes (stage seconds x physics steps per trial; each stage "
          "jitted alone over the update's trials in mid-trial states):")
    head = ["task", "S", "update s", "bare physics s", "one mjx.step ms", "stages: ms per step (share of the sum)",
            "stages x steps s", "DMP s", "learner s", "rest s"]
    body = []
    for r in rows:
        tot = sum(t for _, t in r["stages"])
        st = "; ".join(f"{lab} {t * 1e3:.2f} ({t / tot:.0%})" for lab, t in r["stages"])
        upd = r.get("update", {}).get("run_s", np.nan)
        dmp_s = r["dmp_s"] if np.isfinite(r["dmp_s"]) else 0.0
        body.append([r["task"], r["S"], fmt(upd, ".3f"), fmt(r["bare_s"], ".3f"), fmt(r["step_s"] * 1e3, ".2f"), st,
                     fmt(tot * r["phys_steps"], ".3f"), fmt(r["dmp_s"], ".4f"), fmt(r["learner_s"], ".4f"),
                     fmt(upd - r["bare_s"] - dmp_s - r["learner_s"], ".3f")])
    table(head, body)


# ---------------------------------------------------------------------------- warp

def warp_bench(name: str, a) -> dict:
    exp = build(name, a.sessions, a.set)
    task = exp.task
    pols, ctx = trials(exp, a.sessions)
    n = int(ctx.shape[0])
    out = dict(kind="warp", task=name, S=a.sessions, trials=n, device=device_name())
    res = {}
    jax_roll = jax.jit(jax.vmap(task.rollout))
    prog, lo, co = compiled(jax_roll, pols, ctx)
    with timing_lock(a.lock):
        t = best(prog, pols, ctx, repeats=a.repeats)
    r_jax = jax.device_get(prog(pols, ctx))
    n_dmp = int(np.asarray(r_jax.immediate).shape[-1]) * task.n_primitives
    if name == "grasp":
        n_dmp = task.dmp.n_steps + task.config.n_lift
    steps = n * phys_steps(task, n_dmp)
    res["jax"] = dict(lower_s=lo, compile_s=co, run_s=t, steps_s=steps / t)
    print(f"{name}: JAX impl {n} trials: compile {co:.1f} s, run {t:.3f} s, {steps / t:.3g} physics steps/s", flush=True)
    for graph in a.warp_graph:
        key = "warp" if len(a.warp_graph) == 1 else f"warp ({graph})"
        try:  # the task's own Warp rollout (env.impl=warp): the same trials
            task_w = build(name, a.sessions, [*a.set, "env.impl=warp", f"env.warp_graph={graph}"]).task
            w_roll = jax.jit(jax.vmap(task_w.rollout))
            t0 = time.perf_counter()
            prog, lo, co = compiled(w_roll, pols, ctx)
            t_first = time.perf_counter()
            r_w = jax.device_get(jax.block_until_ready(prog(pols, ctx)))  # Warp builds its kernels here
            first = time.perf_counter() - t_first
            with timing_lock(a.lock):
                t = best(prog, pols, ctx, repeats=a.repeats)
            res[key] = dict(lower_s=lo, compile_s=co, first_call_s=first, run_s=t, steps_s=steps / t,
                            setup_s=t_first - t0)
            print(f"{name}: {key} impl {n} trials: compile {co:.1f} s (first call {first:.1f} s), run {t:.3f} s, "
                  f"{steps / t:.3g} physics steps/s", flush=True)
            out.setdefault("agreement", {})[key] = agreement(r_jax, r_w)
        except Exception as e:  # noqa: BLE001 - reported in the table
            where = traceback.extract_tb(e.__traceback__)[-1]
            msg = str(e).strip().splitlines()
            out.setdefault("warp_error", {})[key] = (f"{type(e).__name__}: {msg[-1] if msg else ''} "
                                                     f"(at {os.path.basename(where.filename)}:{where.lineno})")
            print(f"{name}: {key} rollout failed: {out['warp_error'][key]}", flush=True)
            traceback.print_exc()
    out["impl"] = res
    return out


def total_cost(r) -> np.ndarray:
    return np.sum(np.asarray(r.immediate, float), axis=(-2, -1)) + np.sum(np.asarray(r.terminal, float), axis=-1)


def agreement(ref, other) -> dict:
    """How far ``other``'s per-trial costs and metrics are from ``ref``'s."""
    a, b = total_cost(ref), total_cost(other)
    ta = np.sum(np.asarray(ref.terminal, float), axis=-1)
    tb = np.sum(np.asarray(other.terminal, float), axis=-1)
    scale = max(float(np.std(a)), 1e-12)
    out = dict(cost_mean_ref=float(np.mean(a)), cost_mean=float(np.mean(b)),
               cost_mad=float(np.mean(np.abs(a - b))), cost_mad_over_std=float(np.mean(np.abs(a - b)) / scale),
               terminal_mad=float(np.mean(np.abs(ta - tb))),
               terminal_equal=float(np.mean(np.isclose(ta, tb, atol=1e-3))),
               rank_corr=float(_spearman(a, b)))
    for k in ("success", "lifted", "blowup", "dropped_frac"):
        if k in ref.metrics and k in other.metrics:
            out[f"{k}_ref"] = float(np.mean(ref.metrics[k]))
            out[k] = float(np.mean(other.metrics[k]))
    out["metrics_mad"] = {k: float(np.mean(np.abs(np.asarray(ref.metrics[k], float) - np.asarray(other.metrics[k], float))))
                          for k in sorted(ref.metrics) if k in other.metrics}
    return out


def _spearman(a, b) -> float:
    if len(a) < 2 or np.std(a) == 0 or np.std(b) == 0:
        return np.nan
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def print_warp(rows: list[dict]) -> None:
    print(f"\nMJX implementations on the same trials ({rows[0]['device']}):")
    head = ["task", "trials", "impl", "compile s", "first call s", "run s", "physics steps/s", "mean cost",
            "mean abs(cost - JAX) (/ std)", "terminal equal", "rank corr.", "success (JAX)"]
    body = []
    for r in rows:
        agr = r.get("agreement", {})
        ref_mean = next(iter(agr.values()), {}).get("cost_mean_ref")
        for impl, q in r["impl"].items():
            ag = agr.get(impl, {})
            mean = ag.get("cost_mean") if impl != "jax" else ref_mean
            succ = f"{ag['success']:.3f} ({ag['success_ref']:.3f})" if "success" in ag else "-"
            body.append([r["task"], r["trials"], impl, fmt(q["compile_s"], ".1f"), fmt(q.get("first_call_s"), ".1f"),
                         fmt(q["run_s"], ".3f"), fmt(q["steps_s"]), fmt(mean, ".4g"),
                         f"{fmt(ag.get('cost_mad'), '.3g')} ({fmt(ag.get('cost_mad_over_std'), '.2f')})" if ag else "-",
                         fmt(ag.get("terminal_equal"), ".3f"), fmt(ag.get("rank_corr"), ".3f"), succ])
        for key, err in r.get("warp_error", {}).items():
            body.append([r["task"], r["trials"], key, "failed: " + err, "", "", "", "", "", "", "", ""])
    table(head, body)
    for r in rows:
        for key, ag in r.get("agreement", {}).items():
            mad = ag.get("metrics_mad", {})
            if mad:
                print(f"- {r['task']}, {key}: mean |Warp - JAX| per trial of each metric: "
                      + ", ".join(f"{k} {v:.3g}" for k, v in mad.items()))


# ---------------------------------------------------------------------------- solver

VARIANTS = {  # name: (env overrides, mj_model.opt changes)
    "config": ([], {}),
    "iterations=1": (["env.solver_iterations=1"], {}),
    "iterations=2": (["env.solver_iterations=2"], {}),
    "iterations=8": (["env.solver_iterations=8"], {}),
    "ls_iterations=4": (["env.ls_iterations=4"], {}),
    "ls_iterations=2": (["env.ls_iterations=2"], {}),
    "ls_iterations=16": (["env.ls_iterations=16"], {}),
    "substeps=1": (["env.substeps=1"], {}),
    "substeps=4": (["env.substeps=4"], {}),
    "cone=elliptic": ([], {"cone": mujoco.mjtCone.mjCONE_ELLIPTIC}),
    "jacobian=sparse": ([], {"jacobian": mujoco.mjtJacobian.mjJAC_SPARSE}),
    "jacobian=dense": ([], {"jacobian": mujoco.mjtJacobian.mjJAC_DENSE}),
    "reference": (["env.solver_iterations=20", "env.ls_iterations=20", "env.substeps=4"], {}),
}


def variant_task(name: str, a, overrides, opt):
    exp = build(name, a.sessions, [*a.set, *overrides])
    task = exp.task
    if opt:
        for k, v in opt.items():
            setattr(task.mj_model.opt, k, v)
        task.mjx_model = mjx.put_model(task.mj_model)
        task._data0 = mjx.make_data(task.mjx_model)
    return exp, task


def solver_bench(name: str, a) -> list[dict]:
    exp0 = build(name, a.sessions, a.set)
    pols, ctx = trials(exp0, a.sessions)  # the fixed trials: the same policies for every variant
    n = int(ctx.shape[0])
    lowered = {}
    for v in a.variants:
        over, opt = VARIANTS[v]
        _, task = variant_task(name, a, over, opt)
        t = time.perf_counter()
        lowered[v] = (task, jax.jit(jax.vmap(task.rollout)).lower(pols, ctx), time.perf_counter() - t)
    from concurrent.futures import ThreadPoolExecutor

    def comp(v):
        t = time.perf_counter()
        p = lowered[v][1].compile()
        return v, p, time.perf_counter() - t

    with ThreadPoolExecutor(max_workers=a.compile_threads) as ex:
        progs = {v: (p, co) for v, p, co in ex.map(comp, a.variants)}
    results, rows = {}, []
    with timing_lock(a.lock):
        for v in a.variants:
            task = lowered[v][0]
            p, co = progs[v]
            t = best(p, pols, ctx, repeats=a.repeats)
            results[v] = jax.device_get(p(pols, ctx))
            n_dmp = task.dmp.n_steps + task.config.n_lift if name == "grasp" else 2 * task.dmp.n_steps
            steps = n * phys_steps(task, n_dmp)
            rows.append(dict(kind="solver", task=name, variant=v, trials=n, compile_s=co, lower_s=lowered[v][2],
                             run_s=t, steps_s=steps / t, dmp_steps_s=n * n_dmp / t, device=device_name(),
                             compile_threads=a.compile_threads))
            print(f"{name} {v}: compile {co:.1f} s, run {t:.3f} s, {n * n_dmp / t:.3g} trial-DMP-steps/s", flush=True)
    for r in rows:
        r["vs_config"] = agreement(results["config"], results[r["variant"]]) if "config" in results else {}
        r["vs_reference"] = agreement(results["reference"], results[r["variant"]]) if "reference" in results else {}
    return rows


def print_solver(rows: list[dict]) -> None:
    print(f"\nSolver options, grasp rollouts of {rows[0]['trials']} fixed trials ({rows[0]['device']}; compiled "
          f"{rows[0]['compile_threads']} at a time):")
    base = {r["task"]: r["dmp_steps_s"] for r in rows if r["variant"] == "config"}
    head = ["task", "variant", "compile s", "run s", "trial DMP steps/s", "speed vs config", "physics steps/s",
            "mean cost", "abs(cost - config) (/ std)", "abs(cost - reference) (/ std)", "terminal = reference",
            "rank corr. with reference", "success"]
    body = []
    for r in rows:
        c, f = r["vs_config"], r["vs_reference"]
        body.append([r["task"], r["variant"], fmt(r["compile_s"], ".1f"), fmt(r["run_s"], ".3f"), fmt(r["dmp_steps_s"]),
                     fmt(r["dmp_steps_s"] / base.get(r["task"], np.nan), ".2f"), fmt(r["steps_s"]),
                     fmt(c.get("cost_mean"), ".4g"),
                     f"{fmt(c.get('cost_mad'), '.3g')} ({fmt(c.get('cost_mad_over_std'), '.2f')})",
                     f"{fmt(f.get('cost_mad'), '.3g')} ({fmt(f.get('cost_mad_over_std'), '.2f')})",
                     fmt(f.get("terminal_equal"), ".3f"), fmt(f.get("rank_corr"), ".3f"), fmt(c.get("success"), ".3f")])
    table(head, body)


# ---------------------------------------------------------------------------- main

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=("profile", "warp", "solver", "table"))
    ap.add_argument("--tasks", nargs="+", default=None, choices=sorted(CONFIGS))
    ap.add_argument("--sessions", type=int, default=50)
    ap.add_argument("--programs", nargs="+", default=["update", "evaluate"],
                    choices=["update", "evaluate", "update_evaluating"])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--compile-threads", type=int, default=4, help="solver: variants compiled at once")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--warp-graph", nargs="+", default=["auto"], choices=["auto", "none", "jax", "warp"],
                    help="warp: the CUDA graph modes to measure (env.warp_graph)")
    ap.add_argument("--lock", help="hold this file's lock while timing (parallel processes)")
    ap.add_argument("--json", help="append the rows to this file (JSON lines)")
    ap.add_argument("--files", nargs="*", default=[], help="table: the --json files to print")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides for every task")
    a = ap.parse_args(argv)
    if a.what == "table":
        rows = [json.loads(line) for p in a.files if os.path.exists(p) for line in open(p) if line.strip()]
        for kind, printer in (("profile", print_profile), ("warp", print_warp), ("solver", print_solver)):
            sel = [r for r in rows if r["kind"] == kind]
            if sel:
                printer(sel)
        return 0
    print(f"device: {device_name()} x{len(jax.devices())}; host cores: {os.cpu_count()}; jax {jax.__version__}, "
          f"mujoco {mujoco.__version__}", flush=True)
    tasks = a.tasks or (["grasp"] if a.what == "solver" else ["grasp", "pickplace"])
    measure, printer = {"profile": (profile, print_profile), "warp": (warp_bench, print_warp),
                        "solver": (solver_bench, print_solver)}[a.what]
    rows = []
    for t in tasks:
        got = measure(t, a)
        got = got if isinstance(got, list) else [got]
        emit(got, a.json)  # each task's rows as soon as they are measured
        rows += got
    printer(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
