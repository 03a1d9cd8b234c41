"""What the run-directory tests share: the toy via-point config, its CLI overrides, paths,
the finished run they copy (:func:`start`, ``conftest``'s ``finished`` / ``copy``) and the
digest that shows nothing outside a run changed."""

import hashlib
import os

import yaml

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRAIN = os.path.join(REPO, "train.py")
TEST_CONFIG = os.path.join(REPO, "configs", "test_viapoint.yaml")
# reuse of the best trials, so the checkpointed state has a non-empty trial buffer
OVERRIDES = ["learner.reuse=best", "learner.n_reuse=2", "run.n_sessions=3", "run.plots=false"]
N_UPDATES = 6  # of the finished toy run: checkpoints at 0, 3, 6 (two kept)


def config(**run):
    """The toy config as a dict, with ``run`` fields replaced."""
    with open(TEST_CONFIG) as f:
        d = yaml.safe_load(f)
    d["run"].update(run)
    return d


def perturbed_policies(exp, n: int, seed: int = 20261216):
    """The experiment's initial policy and ``n`` draws of its exploration noise around it,
    stacked [1 + n, ...] (the engines' parity tests roll these out in both engines)."""
    import jax
    import jax.numpy as jnp

    from pi2jax.types import Policy

    pol, noise = exp.policy, exp.noise
    k1, k2 = jax.random.split(jax.random.key(seed))
    theta = pol.theta[None] + jax.random.normal(k1, (n, *pol.theta.shape)) * noise.shape[None, :, :, None]
    goal = pol.goal[None] + jax.random.normal(k2, (n, *pol.goal.shape)) * noise.goal[None]
    return Policy(theta=jnp.concatenate([pol.theta[None], theta]), goal=jnp.concatenate([pol.goal[None], goal]))


def start(out, n=N_UPDATES, overrides=(), **kw):
    """Train the toy run into ``out``: ``n`` updates, a checkpoint every 3, :data:`OVERRIDES`."""
    from pi2jax.trainer import train

    return train(config(n_updates=n, checkpoint_every=3), out_dir=out, overrides=OVERRIDES + list(overrides), **kw)


def resume(out, overrides=(), **kw):
    """Resume the run in ``out`` from its own config."""
    from pi2jax.trainer import train

    return train(None, out_dir=out, resume=True, overrides=list(overrides), **kw)


def digest(path, dirs: bool = False) -> dict:
    """``{relative path: sha256}`` of every regular file under ``path``; links and other
    entries by their kind (a named pipe is never opened); with ``dirs`` every folder too
    (a new empty folder changes it)."""
    out = {}
    for root, folders, files in os.walk(path):
        if dirs:
            out.update({os.path.relpath(os.path.join(root, d), path) + "/": "dir" for d in folders})
        for f in sorted(files):
            p = os.path.join(root, f)
            if os.path.islink(p) or not os.path.isfile(p):
                out[os.path.relpath(p, path)] = ("link", os.readlink(p)) if os.path.islink(p) else "not a file"
                continue
            with open(p, "rb") as fh:
                out[os.path.relpath(p, path)] = hashlib.sha256(fh.read()).hexdigest()
    return out
