"""``env.impl=warp``: MuJoCo Warp inside MJX as the engine of both scenes, on Warp's CPU device.

Fast: the world index a trial derives from the ``vmap``s around it is MJX's flattened world
order (outer axes first) under any nesting, ``jit`` and ``lax.scan``, and a ``vmap`` over an already traced trial is refused (a batch of
experiments vmaps before it jits); the CUDA graph mode
``auto`` is Warp's own capture on a GPU; ``run.backend`` keeps a Warp task on MJX; the
engine is recorded for ``meta.json``.

Slow (compiled programs): at the test configs' sizes the Warp and JAX implementations give
the same trials nearly the same costs. They differ in collision code (Warp's own narrow
phase against MJX-JAX's), solver arithmetic (order of float32 sums, Warp's Cholesky of the
Newton step) and their contact layout, so a borderline grasp (a finger that grazes the
bottle, a bottle that just slips) can go either way, as between MJX and C MuJoCo; a trial
counts as a disagreement when its total cost differs by more than ``COST_TOL`` (grasp:
absolute, costs in [0, 1] + the small acceleration cost) or ``COST_RTOL`` of the larger
one (pick-and-place), and at most ``PARITY_TOLERANCE`` of the trials may disagree (the
C MuJoCo parity tests' share). Among the trials that agree, the costs' order must be nearly
the same (Spearman, ties averaged, at least ``MIN_RANK_CORR``): PI² weighs trials by their
costs' order within a batch, so the order is what learning sees. (Over all trials one
disagreement among the 12 pick-and-place trials already takes Spearman to 0.7, so the
disagreements are bounded by their share instead.) And ``env.impl=warp`` trains: the cost
falls over a few updates.

Needs the ``warp`` extra (``pip install -e ".[test,warp]"``, the README's test command).
"""

import numpy as np
import pytest

import jax
import jax.numpy as jnp

from pi2jax import batch, engines, config as config_lib
from pi2jax.run_dir import engine_record

from toyrun import REPO, perturbed_policies

pytest.importorskip("warp", reason="the warp extra: pip install -e '.[test,warp]'")

from pi2jax_envs import mjx_warp  # noqa: E402

PARITY_TOLERANCE = 0.3
COST_TOL = 0.25  # grasp: absolute (terminal 1 - success in [0, 1])
COST_RTOL = 0.25  # pick-and-place: relative to the larger cost
MIN_RANK_CORR = 0.9


def test_the_world_index_is_mjx_s_flattened_order_under_any_nesting():
    def trial(x, y):
        w = mjx_warp.world(x, y)
        return w.index, jnp.full((), w.n)

    x, y = jnp.zeros((3, 4)), jnp.zeros((5,))
    nested = jax.jit(jax.vmap(jax.vmap(jax.vmap(trial, in_axes=(0, None)), in_axes=(0, None)), in_axes=(None, 0)))
    idx, n = nested(x, y)  # [5, 3, 4]: y outermost, then the rows of x, then its columns
    np.testing.assert_array_equal(idx, np.arange(60).reshape(5, 3, 4))
    assert np.all(n == 60)
    idx1, n1 = jax.jit(trial)(jnp.zeros(()), jnp.zeros(()))  # a trial alone: world 0 of 1
    assert int(idx1) == 0 and int(n1) == 1

    def scanned(x, y):  # read inside a scan, as the rollouts read it
        w = mjx_warp.world(x, y)
        return jax.lax.scan(lambda c, _: (c + w.index, None), jnp.int32(0), None, length=2)[0]

    np.testing.assert_array_equal(jax.vmap(jax.vmap(scanned, in_axes=(0, None)), in_axes=(None, 0))(
        jnp.zeros(2), jnp.zeros(3)), 2 * np.arange(6).reshape(3, 2))


def test_a_vmap_over_an_already_traced_trial_is_refused_not_miscounted():
    # jax.vmap(jax.jit(f)) batches f's traced jaxpr: the world count fixed at its trace (the
    # Data's contact capacity) would leave out the outer level, and its trials would read
    # other worlds' contacts or none
    trial = lambda x: mjx_warp.world(x).index  # noqa: E731
    with pytest.raises(RuntimeError, match="vmap the function first"):
        jax.vmap(jax.jit(jax.vmap(trial)))(jnp.zeros((2, 3)))


def test_a_batch_of_experiments_counts_its_experiment_axis_in_the_world_count():
    # pi2jax.batch.group_functions vmaps the functions behind its first member's jitted
    # programs over the experiments, so Warp's trial sees every level: tracing it is enough
    exps = [config_lib.build(config_lib.load(f"{REPO}/configs/test_grasp.yaml", [f"env.axis={a}", "env.impl=warp",
                                                                                  "run.n_sessions=1"])) for a in "yx"]
    group = batch.group_functions(exps)
    states = jax.tree.map(lambda *xs: jnp.stack(xs), *[m.init(0) for m in group.members])
    ev = jax.eval_shape(group.evaluate, states)
    assert ev.cost.shape == (2, 1)


def test_graph_capture_is_warp_s_own_on_a_gpu_and_refused_on_the_cpu():
    import warp as wp

    modes = wp.JaxCallableGraphMode
    assert mjx_warp.graph_mode("auto", "gpu") == modes.WARP  # 1.3 s per grasp update against 35 s without
    assert mjx_warp.graph_mode("auto", "cpu") == modes.JAX
    assert mjx_warp.graph_mode("warp", "gpu") == modes.WARP
    with pytest.raises(config_lib.ConfigError, match="env.warp_graph=warp"):
        mjx_warp.graph_mode("warp", "cpu")
    with pytest.raises(config_lib.ConfigError, match="env.warp_graph"):
        config_lib.build(config_lib.load(f"{REPO}/configs/test_grasp.yaml", ["env.warp_graph=sometimes"]))


def test_a_warp_task_stays_on_mjx_and_the_run_records_its_engine():
    exp = config_lib.build(config_lib.load(f"{REPO}/configs/test_grasp.yaml", ["env.impl=warp"]))
    assert batch.resolve_backend(exp.task, "auto") == "mjx"  # also on a CPU, where auto is C MuJoCo
    assert engines.select(exp.task, "auto").name == "mjx-warp"
    assert engines.select(exp.task, "auto", "gpu").name == "mjx-warp"
    with pytest.raises(config_lib.ConfigError, match="env.impl=warp"):
        batch.resolve_backend(exp.task, "native")
    env = config_lib.to_dict(exp.config)["env"]
    assert engine_record("mjx", env, "cpu") == {"simulator": "mjx", "impl": "warp", "warp_graph": "jax",
                                                "warp_device": "cpu"}
    assert engine_record("mjx", env, "gpu")["warp_graph"] == "warp"
    assert engine_record("native", env, "cpu") == {"simulator": "native"}


ARMS = {"grasp": [], "pickplace": [], "pickplace-wam": ["env.arm=wam"]}  # the paper's pick-and-place is on the WAM


def _rollouts(name: str, impl: str, policies):
    scene, over = name.split("-")[0], ARMS[name]
    exp = config_lib.build(config_lib.load(f"{REPO}/configs/test_{scene}.yaml", [f"env.impl={impl}", *over]))
    task = exp.task
    f = jax.jit(jax.vmap(jax.vmap(task.rollout, in_axes=(None, 0)), in_axes=(0, None)))  # [N, C]
    r = jax.tree.map(np.asarray, f(policies, task.contexts))
    total = r.immediate.sum(axis=(-2, -1)) + r.terminal.sum(axis=-1)
    return total.ravel(), {k: v.ravel() for k, v in r.metrics.items()}


@pytest.fixture(scope="module", params=list(ARMS))
def both(request):
    name = request.param
    exp = config_lib.build(config_lib.load(f"{REPO}/configs/test_{name.split('-')[0]}.yaml", ARMS[name]))
    policies = perturbed_policies(exp, 5 if name == "grasp" else 11)  # 30 grasp trials (x 5 contexts), 12 pick-and-place
    return name, _rollouts(name, "jax", policies), _rollouts(name, "warp", policies)


@pytest.mark.slow  # compiles both implementations' rollouts of each scene
def test_warp_and_jax_give_the_same_trials_nearly_the_same_costs(both):
    from scipy import stats

    name, (cj, mj), (cw, mw) = both
    assert np.all(np.isfinite(cw)) and cw.shape == cj.shape
    if name == "grasp":
        off = np.abs(cw - cj) > COST_TOL
        assert abs(mw["success"].mean() - mj["success"].mean()) <= 0.15, (mw["success"], mj["success"])
    else:
        off = np.abs(cw - cj) > COST_RTOL * np.maximum(np.abs(cw), np.abs(cj))
        off |= (mw["dropped_frac"] > 0.5) != (mj["dropped_frac"] > 0.5)  # held in one only
    assert off.mean() <= PARITY_TOLERANCE, (name, cj, cw)
    assert stats.spearmanr(cj[~off], cw[~off]).statistic >= MIN_RANK_CORR, (name, cj, cw)
    np.testing.assert_array_equal(mw["blowup"], mj["blowup"])


@pytest.mark.slow  # compiles Warp evaluations of a batch and of one experiment
def test_a_member_of_a_warp_batch_gets_the_costs_it_gets_alone():
    # grasp along y first, x second: x's worlds come after y's in the batch (the initial
    # grasp along x is not borderline: C MuJoCo, MJX and Warp give it the same cost)
    exps = [config_lib.build(config_lib.load(f"{REPO}/configs/test_grasp.yaml", [f"env.axis={a}", "env.impl=warp",
                                                                                  "run.n_sessions=1"])) for a in "yx"]
    group = batch.group_functions(exps)
    states = jax.tree.map(lambda *xs: jnp.stack(xs), *[m.init(0) for m in group.members])
    together = np.asarray(group.evaluate(states).cost)  # [E, S]
    x = group.members[1]
    alone = np.asarray(x.evaluate(x.init(0)).cost)
    assert np.all(together < 0.9), together  # no member loses its contacts (the blow-up cost is 1)
    np.testing.assert_allclose(together[1], alone, atol=1e-3)


@pytest.mark.slow  # a training run on Warp
@pytest.mark.parametrize("name", ["grasp", "pickplace"])  # the WAM's test-size runs first rise, in C MuJoCo too
def test_env_impl_warp_learns(tmp_path, name):
    import json

    from pi2jax.trainer import train

    over = ["env.impl=warp", "run.plots=false", "run.n_updates=4", "run.checkpoint_every=4", *ARMS[name]]
    _, hist = train(f"{REPO}/configs/test_{name.split('-')[0]}.yaml", out_dir=tmp_path / "run", overrides=over)
    cost = np.asarray(hist["cost"])  # [updates + 1, S]
    assert np.all(np.isfinite(cost))
    assert cost[-1].mean() < cost[0].mean(), cost
    meta = json.loads((tmp_path / "run" / "meta.json").read_text())
    assert meta["sessions"][-1]["engine"]["impl"] == "warp"
    assert meta["sessions"][-1]["engine"]["name"] == "mjx-warp"
