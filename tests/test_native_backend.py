"""``run.backend=native``: the grasp trials in C MuJoCo, stepped in lockstep on all cores.

Checked: the batched lockstep equals trial-by-trial replay bitwise (in-process and over 2
worker processes); the two engines agree on the initial policy and on most random policies
(test-mode grasp, the disagreements counted against a stated tolerance; in the fast tier,
like the pick-and-place parity test, though it compiles the MJX rollout); blow-ups become a finite worst cost; the
backend is resolved and refused as documented; the trainer learns, resumes bitwise and
evaluates with it.
"""

import numpy as np
import pytest

import jax
import jax.numpy as jnp

from pi2jax import batch, config as config_lib, evaluate
from pi2jax.config import ConfigError
from pi2jax.trainer import train
from pi2jax_envs.grasp.native import NativeGrasp

from toyrun import REPO, perturbed_policies

pytestmark = pytest.mark.medium

GRASP = f"{REPO}/configs/test_grasp.yaml"
# engines disagree (|success difference| > 0.1) on borderline random grasps: C MuJoCo and MJX
# use different cylinder-capsule collision routines and float64 / float32; at most this share
PARITY_TOLERANCE = 0.3


@pytest.fixture(scope="module")
def exp():
    return config_lib.build(config_lib.load(GRASP))


@pytest.fixture(scope="module")
def policies(exp):
    """The initial policy and 8 perturbations with the config's exploration noise [9, ...]."""
    return perturbed_policies(exp, 8)


def per_trial(task, rollout, policies):
    return jax.jit(jax.vmap(jax.vmap(rollout, in_axes=(None, 0)), in_axes=(0, None)))(policies, task.contexts)


@pytest.fixture(scope="module")
def native(exp, policies):
    return per_trial(exp.task, exp.task.native_rollout, policies)


def test_lockstep_batch_is_trial_by_trial_replay_bitwise(exp, policies):
    task = exp.task
    traj = jax.vmap(task.trajectory)(jax.tree.map(lambda a: a[:3], policies))
    x, xd = np.asarray(traj.x, float), np.asarray(traj.xd, float)
    ctx = np.asarray(task.contexts, float)
    xs, xds = np.repeat(x, len(ctx), 0), np.repeat(xd, len(ctx), 0)
    cs = np.tile(ctx, (x.shape[0], 1))
    one, two = NativeGrasp(task.scene, workers=1).outcomes(xs, xds, cs), NativeGrasp(task.scene, workers=2).outcomes(xs, xds, cs)
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a, b)
    twin = NativeGrasp(task.scene, workers=1)
    for i in range(xs.shape[0]):
        r = twin.rollout(xs[i], cs[i], xd=xds[i])
        assert r["success"] == (one.per_finger[i].mean() if one.ok[i] else 0.0)
        assert r["bottle_lift"] == one.lift[i] and r["lowest_hand_z"] == one.lowest_z[i]


@pytest.mark.slow
def test_the_engines_agree_on_the_initial_policy_and_most_random_ones(exp, policies, native):
    mjx = per_trial(exp.task, exp.task.rollout, policies)
    sm, sn = np.asarray(mjx.metrics["success"]), np.asarray(native.metrics["success"])
    np.testing.assert_array_equal(sm[0], sn[0])  # the demonstration, in every context
    ok = (np.asarray(mjx.metrics["blowup"]) == 0) & (np.asarray(native.metrics["blowup"]) == 0)
    # the costs share their JAX part (DMP accelerations) exactly
    np.testing.assert_allclose(np.asarray(mjx.immediate)[ok], np.asarray(native.immediate)[ok], rtol=1e-5)
    disagree = np.abs(sm - sn) > 0.1
    print(f"engines disagree on {disagree.sum()} of {disagree.size} trials")
    assert disagree.mean() <= PARITY_TOLERANCE, (sm, sn)
    assert abs(sm.mean() - sn.mean()) <= 0.15


def test_a_blowup_is_a_finite_worst_cost(exp, policies):
    task = exp.task
    bad = jax.tree.map(lambda a: a[:1], policies)._replace(goal=policies.goal[:1].at[:, :, 0].set(jnp.nan))
    r = per_trial(task, task.native_rollout, bad)
    assert np.all(np.asarray(r.metrics["blowup"]) == 1.0)
    total = np.asarray(r.immediate).sum(axis=(-1, -2)) + np.asarray(r.terminal).sum(-1)
    assert np.all(np.isfinite(total)) and np.all(total >= task.config.blowup_cost)


def test_backend_is_resolved_and_refused_as_documented(exp):
    toy = config_lib.build(config_lib.load(f"{REPO}/configs/test_viapoint.yaml"))
    assert batch.resolve_backend(exp.task, "auto") == ("native" if jax.default_backend() == "cpu" else "mjx")
    assert batch.resolve_backend(exp.task, "mjx") == "mjx"
    assert batch.resolve_backend(toy.task, "auto") == "mjx"
    with pytest.raises(ConfigError, match="run.backend=native: task 'viapoint' has no C MuJoCo rollout"):
        batch.resolve_backend(toy.task, "native")
    with pytest.raises(ConfigError, match=r"run.backend: .warp. is not one of \[.auto., .mjx., .native.\]"):
        config_lib.load(GRASP, ["run.backend=warp"])


def _leaves(tree):
    return [np.asarray(jax.random.key_data(a) if jnp.issubdtype(a.dtype, jax.dtypes.prng_key) else a)
            for a in jax.tree.leaves(tree)]


@pytest.mark.slow
def test_staged_programs_equal_the_callback_ones_and_hold_no_host_callback():
    """The trainer's native programs run the C MuJoCo batch between two jitted halves
    (cacheable); they give what one program with the host callback gives, bitwise, in the
    same layout (every trial in one vmap over the flat trial axis)."""
    e = config_lib.build(config_lib.load(GRASP, ["run.backend=native"]))
    view = batch.backend_task(e.task, "native")
    assert view.stages is not None and batch.tasks.capabilities(e.task).native_stages
    staged = batch.functions(e)
    callback = batch.batched(view, e.learner, e.policy, e.noise, e.config.run.n_sessions)
    states = staged.init(0)
    for name in ("update", "evaluate", "update_evaluating"):
        a, b = getattr(staged, name)(states), getattr(callback, name)(states)
        for x, y in zip(_leaves(a), _leaves(b)):
            np.testing.assert_array_equal(x, y, err_msg=name)
    ev_staged = evaluate.batched_per_context(view, e.learner)(states.policy)
    def one(p, rs):  # per_context_evaluation from a policy's rollouts [C]
        per_context, control, metrics = batch.context_costs(e.learner, p, rs)
        metrics["control_cost"] = jnp.broadcast_to(control, per_context.shape)
        return evaluate.ContextEvaluation(cost=per_context + control, metrics=metrics)

    contexts = jnp.asarray(view.contexts)  # the callback rollouts laid out as the staged ones: one flat vmap
    ev_callback = jax.jit(lambda pols: jax.vmap(one)(pols, batch.flat_rollouts(view, pols, contexts)))(states.policy)
    for x, y in zip(_leaves(ev_staged), _leaves(ev_callback)):
        np.testing.assert_array_equal(x, y)
    first, second = staged.programs["update"]
    text = first.lower(states, staged.contexts, staged.params).as_text()
    assert "callback" not in text.lower()
    assert "callback" in callback.programs["update"].lower(states, callback.contexts, callback.params).as_text().lower()


@pytest.mark.slow  # three training runs
def test_trainer_learns_resumes_bitwise_and_evaluates_with_it(tmp_path):
    over = ["run.backend=native", "run.plots=false"]
    straight, h_straight = train(GRASP, out_dir=tmp_path / "a", overrides=over)
    train(GRASP, out_dir=tmp_path / "b", overrides=[*over, "run.n_updates=1"])
    resumed, h_resumed = train(None, out_dir=tmp_path / "b", resume=True, overrides=["run.n_updates=2"])
    for a, b in zip(jax.tree.leaves(straight), jax.tree.leaves(resumed)):
        np.testing.assert_array_equal(np.asarray(jax.random.key_data(a) if jnp.issubdtype(a.dtype, jax.dtypes.prng_key)
                                                 else a), np.asarray(jax.random.key_data(b) if jnp.issubdtype(
                                                     b.dtype, jax.dtypes.prng_key) else b))
    np.testing.assert_array_equal(h_straight["cost"], h_resumed["cost"])
    assert np.all(np.isfinite(h_straight["cost"]))
    report = evaluate.evaluate_run(tmp_path / "a", write=False)
    assert report["backend"] == "native"
    learned = np.asarray(report["all_contexts"]["learned"]["cost"]["values"])
    np.testing.assert_allclose(learned, h_straight["cost"][-1], rtol=1e-5)  # the trainer's last evaluation


def test_the_run_records_the_backend_it_resolved(tmp_path):
    import yaml

    train(f"{REPO}/configs/test_viapoint.yaml", out_dir=tmp_path / "toy", overrides=["run.n_updates=1", "run.plots=false"])
    assert config_lib.load(f"{REPO}/configs/test_viapoint.yaml").run.backend == "auto"  # the default
    assert yaml.safe_load((tmp_path / "toy" / "config.yaml").read_text())["run"]["backend"] == "mjx"


@pytest.mark.slow
def test_one_worker_pool_runs_at_a_time(exp):
    """A process that makes one engine after another (experiments in a row) keeps the
    processes of the last one only; an ended pool starts again when it is used."""
    a, b = NativeGrasp(exp.task.scene, workers=2), NativeGrasp(exp.task.scene, workers=2)
    try:
        a.start()
        assert len(a.pool._procs) == 2
        b.start()
        assert a.pool._procs == [] and len(b.pool._procs) == 2
        traj = exp.task.trajectory(exp.policy)
        x = np.repeat(np.asarray(traj.x, float)[None], 8, 0)
        xd = np.repeat(np.asarray(traj.xd, float)[None], 8, 0)
        ctx = np.zeros((8, 3))
        out = a.outcomes(x, xd, ctx)  # restarts a, ends b
        assert len(a.pool._procs) == 2 and b.pool._procs == [] and np.all(np.isfinite(out.lift))
    finally:
        a.close()
        b.close()
