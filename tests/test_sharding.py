"""Sessions sharded over several (forced host) devices give the single-device result (up to
float32 reduction order: XLA may split a reduction differently per device count, which moves
theta by a few 1e-6 relative on some CPUs), and a checkpoint written by a sharded run resumes
on one device."""

import os
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.slow

SCRIPT = textwrap.dedent(
    """
    import os, sys
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
    import jax, numpy as np
    from pi2jax import trainer
    from pi2jax.config import ConfigError
    out = sys.argv[1]
    assert len(jax.devices()) == 4, jax.devices()
    base = ["run.n_sessions=4", "run.plots=false", "run.checkpoint_every=1"]
    one, _ = trainer.train("configs/test_viapoint.yaml", out_dir=out + "/one", overrides=base)
    four, _ = trainer.train("configs/test_viapoint.yaml", out_dir=out + "/four", overrides=base + ["run.devices=4"])
    assert len(four.policy.theta.sharding.device_set) == 4

    def close(a, b):  # float32 sums in another order: 1e-5 relative to the array's scale
        a, b = np.asarray(a), np.asarray(b)
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5 * np.abs(b).max())

    close(one.policy.theta, four.policy.theta)
    close(one.policy.goal, four.policy.goal)
    # half the run sharded over 4 devices, the rest resumed on one device
    trainer.train("configs/test_viapoint.yaml", out_dir=out + "/mixed", overrides=base + ["run.devices=0", "run.n_updates=3"])
    mixed, _ = trainer.train(None, out_dir=out + "/mixed", resume=True, overrides=["run.devices=1", "run.n_updates=6"])
    close(one.policy.theta, mixed.policy.theta)
    try:
        trainer.train("configs/test_viapoint.yaml", out_dir=out + "/bad", overrides=["run.n_sessions=3", "run.devices=4"])
    except ConfigError as e:
        assert "run.n_sessions" in str(e), e
    else:
        raise AssertionError("3 sessions over 4 devices was accepted")
    assert not os.path.exists(out + "/bad")
    print("SHARDING-OK")
    """
)


def test_sharded_sessions_equal_single_device(tmp_path):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path)], cwd=root, env=env, capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0 and "SHARDING-OK" in r.stdout, r.stdout[-3000:] + r.stderr[-3000:]
