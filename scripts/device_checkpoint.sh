#!/usr/bin/env bash
# A small GPU-made run whose checkpoint 3 tests/test_gpu_checkpoint.py resumes on the CPU and
# compares with the GPU's own updates 4 and 5 (checkpoints 3 and 5, a filled trial buffer):
# $OUT/gpu_viapoint.tar.gz, to be copied to tests/fixtures/. Expects mujoco importable.
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/device}
g=/tmp/gpu_ckpt/gpu_viapoint
rm -rf "$g" && mkdir -p "$OUT" \
  && python3 train.py configs/test_viapoint.yaml run.n_sessions=2 run.n_updates=5 run.checkpoint_every=3 \
       run.plots=false learner.reuse=best learner.n_reuse=2 --out-dir "$g" --quiet \
  && python3 -c "import jax; d = jax.devices()[0]; print(d.platform, d.device_kind, jax.__version__)" > "$g/made_on.txt" \
  && tar czf "$OUT/gpu_viapoint.tar.gz" -C "$(dirname "$g")" gpu_viapoint && cat "$g/made_on.txt"
