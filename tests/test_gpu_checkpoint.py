"""A checkpoint written on a GPU resumes on the CPU.

``tests/fixtures/gpu_viapoint.tar.gz`` is a whole run directory made on a GPU as
``docs/gpu.md`` (Checkpoints across devices) describes (``configs/test_viapoint.yaml``, 2
sessions, reuse of the best trials so the trial buffer is filled, 5 updates, checkpoints 3
and 5; ``made_on.txt`` names the device: an NVIDIA H100 with JAX 0.11.2). The test drops checkpoint 5, resumes from
checkpoint 3 on this machine's CPU and compares the CPU's updates 4 and 5 with the GPU's own.
Skipped (and said so in the summary) where the fixture is missing.
"""

import json
import os
import shutil
import tarfile

import jax
import numpy as np
import pytest

from pi2jax.checkpoint import Checkpoints, to_arrays
from pi2jax.trainer import train

FIXTURE = os.path.join(os.path.dirname(__file__), "fixtures", "gpu_viapoint.tar.gz")

pytestmark = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")


def _rows(path):
    with open(os.path.join(path, "metrics.jsonl")) as f:
        return [json.loads(line) for line in f]


@pytest.mark.skipif(not os.path.exists(FIXTURE), reason="no GPU-made fixture: make one on a GPU as docs/gpu.md "
                    "(Checkpoints across devices) says and copy it to tests/fixtures/")
@pytest.mark.medium
def test_gpu_checkpoint_resumes_on_cpu(tmp_path):
    with tarfile.open(FIXTURE) as tar:
        tar.extractall(tmp_path, filter="data")
    run = tmp_path / "gpu_viapoint"
    made_on = (run / "made_on.txt").read_text().split()
    assert made_on[0] == "gpu", made_on  # written on a CUDA device
    assert jax.devices()[0].platform == "cpu"
    gpu_rows = _rows(run)
    assert [r["update"] for r in gpu_rows] == list(range(6))
    gpu_final = dict(np.load(run / "final_policy.npz"))
    with Checkpoints(run / "checkpoints", create=False) as ck:
        assert ck.steps() == [3, 5]
    shutil.rmtree(run / "checkpoints" / "5")
    os.remove(run / "final_policy.npz")

    states, history = train(None, out_dir=run, resume=True)  # checkpoint 3 restored on the CPU

    cpu_rows = _rows(run)
    assert [r["update"] for r in cpu_rows] == list(range(6))
    for r in cpu_rows[:4]:  # updates 0..3 are the GPU's, kept as they were
        assert r == gpu_rows[r["update"]]
    for u in (4, 5):  # the same updates computed on the CPU (float32 on another device)
        # the noise-free cost of a float32 rollout differs by 1.0e-4 / 1.2e-4 (relative) between
        # the H100 and a CPU at updates 4 / 5 (measured); goals and noise came out identical
        np.testing.assert_allclose(cpu_rows[u]["cost"], gpu_rows[u]["cost"], rtol=1e-3)
        np.testing.assert_allclose(cpu_rows[u]["goal"], gpu_rows[u]["goal"], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(cpu_rows[u]["noise_shape"], gpu_rows[u]["noise_shape"], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(states.policy.theta), gpu_final["theta"], rtol=1e-4, atol=1e-3)
    assert np.asarray(states.update).tolist() == [5, 5]
    assert history["cost"][-1].mean() < history["cost"][0].mean()
    arrays = to_arrays(states)
    assert all(np.isfinite(v).all() for v in arrays.values() if np.issubdtype(v.dtype, np.floating))
