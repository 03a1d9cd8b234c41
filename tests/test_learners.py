"""Learners as values (pi2jax.learners): the config table, the PI²SEQ strategy as traced
data (the same numbers as the strategy as a constant, one program for all four), a learner
of one's own (the one of docs/learners.md) trained through the trainer and resumed, and
the evosax state's earlier checkpoint layout refused with a clear error."""

import dataclasses
import os
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pi2jax import checkpoint, dmp, learner, learners, trainer
from pi2jax.checkpoint import CheckpointError
from pi2jax.exploration import Noise
from pi2jax.learners import path_integral
from pi2jax.types import Policy

pytestmark = pytest.mark.medium

REPO = Path(__file__).resolve().parent.parent
VIAPOINT = str(REPO / "configs" / "test_viapoint.yaml")
K, P, D, B = 6, 2, 2, 4


def _cfg(**kw) -> learner.LearnerConfig:
    d = dmp.DmpConfig(n_dims=D, n_basis=B, duration=0.5, dt=0.05)
    return learner.LearnerConfig(dmp=d, n_primitives=P, n_trials=K, **kw)


def _policy() -> Policy:
    rng = np.random.default_rng(0)
    return Policy(theta=jnp.asarray(rng.normal(size=(P, D, B))), goal=jnp.asarray(rng.normal(size=(P, D))))


NOISE = Noise(shape=jnp.full((P, D), 2.0), goal=jnp.full((P, D), 0.1))


def _cost_fn(cfg):
    """Costs of K parameter sets: a quadratic in theta and goal spread over the T steps."""
    t = cfg.dmp.n_steps

    def costs(pol: Policy) -> learner.Costs:
        per = jnp.sum((pol.theta - 1.0) ** 2, axis=(-1, -2)) + jnp.sum((pol.goal + 0.5) ** 2, axis=-1)  # [K, P]
        ramp = jnp.linspace(0.5, 1.5, t)
        return learner.Costs(immediate=per[..., None] * ramp / t, terminal=0.1 * per)

    return costs


# ---------------------------------------------------------------------------- the table


@pytest.mark.parametrize("fields,constructor", [
    ({}, learners.pi2),
    (dict(weighting="pibb"), learners.pibb),
    (dict(covariance="diagonal"), learners.pi2_cma),
    (dict(covariance="full"), learners.pi2_cma),
    (dict(weighting="pibb", covariance="diagonal"), learners.pibb_cma),
    (dict(covariance="csa"), learners.pi2_csa),
    (dict(weighting="pibb", covariance="csa"), learners.pibb_csa),
    (dict(covariance="levels"), learners.pi2_levels),
    (dict(weighting="pibb", covariance="levels"), learners.pibb_levels),
    (dict(optimizer="cma_es"), learners.cma),
    (dict(optimizer="sep_cma_es"), learners.sep_cma),
    (dict(optimizer="simple_es"), learners.simple_es),
])
def test_the_table_maps_every_config_to_its_constructor(fields, constructor):
    cfg = _cfg(**fields)
    assert learners.TABLE[(cfg.optimizer, cfg.weighting, cfg.covariance)] is constructor
    if cfg.optimizer != "pi2":
        pytest.importorskip("evosax")
    lrn = learners.from_config(cfg)
    assert isinstance(lrn, learners.Learner)
    state = lrn.init(jax.random.key(0), _policy(), NOISE, lrn.default_params)
    want = learners.EvosaxState if cfg.optimizer != "pi2" else learner.LearnerState
    assert type(state) is want
    samples, state = lrn.ask(state, lrn.default_params)
    new, metrics = lrn.tell(state, samples, _cost_fn(cfg)(samples.policy), lrn.default_params)
    assert int(new.update) == 1 and int(metrics.n_valid) == K
    # the config-taking wrappers are the same learner with the same params
    ref = learner.tell(learner.ask(learner.init(jax.random.key(0), _policy(), NOISE, cfg), cfg)[1], samples,
                       _cost_fn(cfg)(samples.policy), cfg)
    for a, b in zip(jax.tree.leaves(ref.policy), jax.tree.leaves(new.policy)):
        np.testing.assert_array_equal(a, b)


def test_the_table_has_a_learner_for_every_combination_the_config_accepts():
    """Every (optimizer, weighting, covariance) that ``LearnerConfig`` accepts has a row,
    and every row is one it accepts."""
    import itertools

    from pi2jax import pi2

    accepted = set()
    for key in itertools.product(learner.OPTIMIZERS, pi2.WEIGHTINGS, learner.COVARIANCE_MODES):
        try:
            _cfg(**dict(zip(("optimizer", "weighting", "covariance"), key)))
        except ValueError:
            continue
        accepted.add(key)
    assert accepted == set(learners.TABLE)


def test_each_covariance_mode_has_its_exploration_rule():
    for mode in learner.COVARIANCE_MODES:
        assert path_integral.rule_of(_cfg(covariance=mode)).name == mode
    assert path_integral.CSA.initial is not None and path_integral.LEVELS.trial_scale is not None
    with pytest.raises(ValueError, match="'diagonal' or 'full', got 'csa'"):
        path_integral.adapted("csa")


def test_a_combination_without_a_learner_is_named():
    cfg = dataclasses.replace(_cfg(), weighting="pibb")
    object.__setattr__(cfg, "optimizer", "cma_es")  # past the config's own check
    with pytest.raises(ValueError, match="no learner for optimizer='cma_es', weighting='pibb', covariance='decay'"):
        learners.from_config(cfg)


def test_an_unknown_strategy_is_named():
    with pytest.raises(ValueError, match="strategy must be one of .* got 'both'"):
        path_integral.StrategyMask.of("both")


# ---------------------------------------------------------------------------- the strategy as data


FAMILY = [(dict(reuse="best", n_reuse=2), "pi2 + reuse"), (dict(weighting="pibb", reuse="importance"), "pibb + importance"),
          (dict(covariance="diagonal"), "pi2_cma"), (dict(weighting="pibb", covariance="full"), "pibb_cma"),
          (dict(weighting="pibb", covariance="csa", covariance_rate=0.3), "pibb_csa"),
          (dict(covariance="csa", reuse="best", n_reuse=2), "pi2_csa + reuse"),
          (dict(covariance="levels"), "pi2_levels")]


STRATEGIES = ("shape", "goal", "greedy", "sequence")


@pytest.mark.usefixtures("x64")
@pytest.mark.parametrize("fields", [pytest.param(f, id=n, marks=() if n == "pibb_csa" else pytest.mark.slow)
                                    for f, n in FAMILY])
def test_a_traced_strategy_learns_as_the_constant_one(fields):
    """Two updates of each strategy with the strategy as [] bool arrays (one jitted
    program, vmapped over the four strategies) equal those with the strategy as Python
    bools (the branches of a constant, as the config-taking functions run it)."""
    cfgs = [_cfg(strategy=s, control_cost=1e-3, **fields) for s in STRATEGIES]
    lrn = learners.from_config(cfgs[0])  # the strategy is in the params only
    cost_fn = _cost_fn(cfgs[0])

    def run(lr, params, n=2):
        state = lr.init(jax.random.key(1), _policy(), NOISE, params)
        for _ in range(n):
            samples, state = lr.ask(state, params)
            state, _ = lr.tell(state, samples, cost_fn(samples.policy), params)
        return state

    masks = [path_integral.StrategyMask.of(s).traced() for s in STRATEGIES]
    stacked = lrn.default_params._replace(strategy=jax.tree.map(lambda *m: jnp.stack(m), *masks))
    axes = jax.tree.map(lambda _: None, lrn.default_params)._replace(strategy=path_integral.StrategyMask(0, 0, 0))
    got = jax.jit(jax.vmap(lambda p: run(lrn, p), in_axes=(axes,)))(stacked)
    for i, (strategy, cfg) in enumerate(zip(STRATEGIES, cfgs)):
        want = run(learners.from_config(cfg), learners.from_config(cfg).default_params)
        for a, b in zip(jax.tree.leaves(want), jax.tree.leaves(jax.tree.map(lambda x: x[i], got))):
            if jnp.issubdtype(a.dtype, jnp.floating):
                np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12, err_msg=strategy)
        if strategy == "shape":  # what a strategy does not learn stays exactly
            np.testing.assert_array_equal(got.policy.goal[i], _policy().goal)
        if strategy == "goal":
            np.testing.assert_array_equal(got.policy.theta[i], _policy().theta)


def test_the_four_strategies_lower_to_one_program():
    cfg_of = {s: _cfg(strategy=s, reuse="best", n_reuse=2) for s in ("shape", "goal", "greedy", "sequence")}
    texts = set()
    for cfg in cfg_of.values():
        lrn = learners.from_config(cfg)
        params = lrn.default_params._replace(strategy=lrn.default_params.strategy.traced())
        state = jax.eval_shape(lambda k, c=cfg, lr=lrn: lr.init(k, _policy(), NOISE, None), jax.random.key(0))

        def update(s, p, lr=lrn, c=cfg):
            samples, s = lr.ask(s, p)
            return lr.tell(s, samples, _cost_fn(c)(samples.policy), p)

        text = jax.jit(update).lower(state, params).as_text()
        texts.add(re.sub(r"@([A-Za-z_][\w.]*?)_\d+\b", r"@\1", text))
    assert len(texts) == 1


def test_the_trainer_runs_the_strategies_in_one_program(tmp_path):
    """The trainer's update programs take the params as an argument: the lowered update of
    strategy 'shape' is that of 'sequence' (two experiments, one compiled program)."""
    from pi2jax import batch
    from pi2jax import config as config_lib

    texts = []
    for strategy in ("sequence", "sequence", "shape"):  # the first lowering of a process differs (see test_compile_cache)
        exp = config_lib.build(config_lib.load(VIAPOINT, [f"learner.strategy={strategy}"]))
        fns = batch.batched(exp.task, exp.learner, exp.policy, exp.noise, 2)
        states = jax.eval_shape(fns.init, 0)
        text = fns.programs["update"].lower(states, fns.contexts, fns.params).as_text()
        texts.append(re.sub(r"@([A-Za-z_][\w.]*?)_\d+\b", r"@\1", text))
    assert texts[1] == texts[2]


# ---------------------------------------------------------------------------- a learner of one's own


def _docs_learner():
    text = (REPO / "docs" / "learners.md").read_text()
    section = text.split("## A learner of your own, in one file", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1
    namespace = {"__name__": "docs_learner"}
    exec(compile(blocks[0], "docs/learners.md", "exec"), namespace)
    return namespace["random_search"]


def test_the_docs_learner_trains_the_viapoint_task_through_the_trainer():
    random_search = _docs_learner()
    states, history = trainer.train(VIAPOINT, in_memory=True, learner=random_search)
    assert type(states).__name__ == "SearchState"
    cost = np.asarray(history["cost"])  # [U + 1, S]
    assert cost.shape == (7, 2)
    assert np.all(cost[-1] < 0.7 * cost[0])  # it learns (0.134 -> 0.080, 0.068)
    np.testing.assert_allclose(np.asarray(history["noise_shape"])[-1], 20.0 * 0.9**6, rtol=1e-5)  # its params act


def test_the_docs_learner_checkpoints_and_resumes_bitwise(tmp_path):
    random_search = _docs_learner()
    out = str(tmp_path / "run")
    trainer.train(VIAPOINT, out, overrides=["run.n_updates=2"], learner=random_search)
    resumed, _ = trainer.train(None, out, resume=True, overrides=["run.n_updates=4"], learner=random_search)
    whole, _ = trainer.train(VIAPOINT, in_memory=True, overrides=["run.n_updates=4"], learner=random_search)
    for a, b in zip(jax.tree.leaves(resumed.policy), jax.tree.leaves(whole.policy)):
        np.testing.assert_array_equal(a, b)
    assert sorted(os.listdir(os.path.join(out, "checkpoints")))[-1] == "4"


# ---------------------------------------------------------------------------- checkpoints


def test_the_evosax_state_of_the_earlier_layout_is_refused_clearly():
    pytest.importorskip("evosax")
    cfg = _cfg(optimizer="sep_cma_es")
    state = learner.init(jax.random.key(0), _policy(), NOISE, cfg)
    arrays = checkpoint.to_arrays(state)
    old = {("baseline." + k[3:] if k.startswith("es.") else "buffer.mean." + k[7:] if k.startswith("origin.") else k): v
           for k, v in arrays.items()}
    with pytest.raises(CheckpointError, match="earlier layout of the evosax learners' state"):
        checkpoint.from_arrays(old, state)
    back = checkpoint.from_arrays(arrays, state)
    for a, b in zip(jax.tree.leaves(back.es), jax.tree.leaves(state.es)):
        np.testing.assert_array_equal(a, b)


def test_a_traced_zero_control_cost_adds_exact_zeros_where_the_control_cost_overflows():
    """float32 trials so far out that ``|theta + M eps|^2`` overflows: r = 0 as a traced
    value learns as r = 0 as a constant (no ``0 * inf = NaN``)."""
    cfg = _cfg(strategy="shape", control_cost=0.0)
    lrn = learners.from_config(cfg)
    policy = jax.tree.map(lambda x: x.astype(jnp.float32), _policy())
    state = lrn.init(jax.random.key(0), policy, Noise(shape=1e19, goal=0.0), lrn.default_params)
    samples, state = lrn.ask(state, lrn.default_params)
    costs = learner.Costs(immediate=jnp.ones((K, P, cfg.dmp.n_steps)), terminal=jnp.zeros((K, P)))
    want = lrn.tell(state, samples, costs, lrn.default_params)[0]
    got = jax.jit(lambda p: lrn.tell(state, samples, costs, p)[0])(lrn.default_params)
    assert bool(jnp.all(jnp.isfinite(want.policy.theta)))
    np.testing.assert_array_equal(got.policy.theta, want.policy.theta)
