#!/usr/bin/env bash
# Run the paper's experiments (scripts/reproduce_paper.py) on a GPU node without network,
# packing what has finished as it goes (docs/gpu.md).
#
#   OUT=results bash scripts/offline_run.sh                                 # everything, 50 sessions
#   OUT=results ONLY=grasp_y LIMIT_S=3000 bash scripts/offline_run.sh --set learner.n_trials=20
#
# Arguments are passed on to scripts/reproduce_paper.py (after the ones set here, so they win).
# Before: on a machine with network, `scripts/offline_wheels.sh download` and
# `python3 -m pip wheel --no-deps . -w .whl` (pi2jax itself: tasks are found through its
# installed metadata); copy the repository with its .whl/ folder to the node. Where MuJoCo
# MJX or pi2jax is not importable, the wheels are installed into $SITE, without network.
#
# Environment (all optional):
#   OUT       output folder (default runs/offline). The runs go to $OUT/paper; a copy without
#             checkpoints is packed into $OUT/paper.tar.gz every PACK_S seconds (default 60)
#             and at the end, so a job stopped by its time limit still returns what finished.
#   SESSIONS  sessions per experiment (default 50)
#   JOBS      experiments at once, each its own process (default: half the cores); their
#             compilations run on the host's cores in parallel while they share the GPU
#   ONLY      runs or groups for --only (default: all)
#   LIMIT_S   stop the experiments after this many seconds, then render the tables of what
#             finished ($OUT/paper/results/*.json -> $OUT/paper/results.md). A SIGTERM to
#             this script (a scheduler's) does the same. A stopped run
#             keeps its last checkpoint (every run.checkpoint_every updates):
#             `python3 train.py --resume $OUT/paper/<run>` continues it.
#   WHEELS    the carried wheels (default .whl)
#   SITE      where they are installed when needed (default ${TMPDIR:-/tmp}/pi2jax-site)
#   CACHE     JAX's persistent compilation cache (default $OUT/jax_cache)
# Relative paths are taken from the repository root.
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/offline}
WHEELS=${WHEELS:-.whl}
SITE=${SITE:-${TMPDIR:-/tmp}/pi2jax-site}
mkdir -p "$OUT/paper"

if ! python3 -c "import mujoco.mjx, pi2jax_envs" >/dev/null 2>&1; then
  TARGET=$SITE bash scripts/offline_wheels.sh install "$WHEELS" || exit 1
  export PYTHONPATH=$SITE${PYTHONPATH:+:$PYTHONPATH}
fi
# several processes share one GPU: none may take most of its memory up front
export XLA_PYTHON_CLIENT_PREALLOCATE=false PYTHONUNBUFFERED=1

pack() {
  tar czf "$OUT/paper.tar.gz.tmp" --exclude=checkpoints -C "$OUT" paper 2>/dev/null \
    && mv "$OUT/paper.tar.gz.tmp" "$OUT/paper.tar.gz"
}
( while sleep "${PACK_S:-60}"; do pack; done ) &
packer=$!
gpu=$(nvidia-smi --query-gpu=name,memory.total --format=csv,noheader 2>/dev/null) && echo "$gpu" > "$OUT/paper/gpu.txt"

log=$OUT/paper/reproduce.log
: > "$log"
setsid python3 scripts/reproduce_paper.py --out "$OUT/paper" --sessions "${SESSIONS:-50}" \
  --jobs "${JOBS:-$(( ($(nproc) + 1) / 2 ))}" ${ONLY:+--only "$ONLY"} --cache-dir "${CACHE:-$OUT/jax_cache}" \
  "$@" > "$log" 2>&1 &
pid=$!
tail -n +1 -f --pid="$pid" "$log" &
stop() {  # SIGTERM to the experiments' process group; SIGKILL what is left after 30 s
  kill -TERM -- -"$pid" 2>/dev/null
  for _ in $(seq 30); do kill -0 "$pid" 2>/dev/null || return 0; sleep 1; done
  kill -KILL -- -"$pid" 2>/dev/null
}
trap 'stop' TERM INT
killer=
if [ -n "${LIMIT_S:-}" ]; then
  ( sleep "$LIMIT_S"; echo "offline_run: LIMIT_S=$LIMIT_S reached, stopping" >> "$log"; stop ) &
  killer=$!
fi
wait "$pid"; rc=$?
while kill -0 "$pid" 2>/dev/null; do wait "$pid"; rc=$?; done  # a trapped signal interrupts wait
[ -n "$killer" ] && kill "$killer" 2>/dev/null
kill "$packer" 2>/dev/null
if [ "$rc" -ne 0 ] && [ -d "$OUT/paper/results" ]; then  # stopped or failed: the tables of whatever finished
  python3 scripts/reproduce_paper.py --render-only "$OUT/paper/results" >> "$log" 2>&1 || echo "offline_run: no tables" >&2
fi
pack
echo "offline_run: exit $rc; results in $OUT/paper, packed in $OUT/paper.tar.gz"
exit "$rc"
