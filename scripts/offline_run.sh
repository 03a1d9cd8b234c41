#!/usr/bin/env bash
# One call on an offline GPU node: install the carried MuJoCo/MJX wheels (scripts/offline_wheels.sh),
# then run the paper's experiments at $SESSIONS sessions with $JOBS runs in parallel, into $OUT/paper.
#   SESSIONS=50 JOBS=7 ONLY=grasp,pickplace,strategies bash scripts/device_paper.sh
# A copy of the run directories (without checkpoints) is packed into $OUT/paper.tar.gz every
# minute, so a call that runs out of time still returns what finished.
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/device}
mkdir -p "$OUT/paper"
source scripts/device_env.sh
start_paper_side  # packer, GPU name, GPU_CHECKPOINT fixture (device_env.sh)
python3 scripts/reproduce_paper.py --out "$OUT/paper" --sessions "${SESSIONS:-50}" --jobs "${JOBS:-7}" \
  ${ONLY:+--only "$ONLY"} --cache-dir /tmp/jax_cache ${EXTRA:-} 2>&1 | tee "$OUT/paper/reproduce.log"
rc=$?
kill $packer 2>/dev/null
wait
pack
exit $rc
