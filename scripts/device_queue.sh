#!/usr/bin/env bash
# One device call that runs a queue of single experiments of scripts/reproduce_paper.py, $JOBS
# at a time, until $QUEUE_S seconds have passed; then redoes every output folder's tables
# (--tables-only) from what finished. A queue file has one run per line:
#   <folder under $OUT/paper> <run name> [--set KEY=VALUE ...]
# (blank lines and # comments are skipped; lines run in order, earlier lines first).
# Run folders (without checkpoints) are packed into $OUT/paper.tar.gz every minute, so a call
# that runs out of time still returns what finished.
#   OUT=... QUEUE=scripts/queues/issue9_gpu.txt SESSIONS=50 JOBS=8 QUEUE_S=540 bash scripts/device_queue.sh
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/device}
mkdir -p "$OUT/paper"
source scripts/device_env.sh
export OUT SESSIONS=${SESSIONS:-50}
start_paper_side  # packer, GPU name, GPU_CHECKPOINT fixture (device_env.sh)
one() {  # folder name [args...]: one run, its log in the folder
  local dir=$1 name=$2; shift 2
  mkdir -p "$OUT/paper/$dir"
  local t=$(date +%s)
  python3 scripts/reproduce_paper.py --out "$OUT/paper/$dir" --sessions "$SESSIONS" --only "$name" \
    --cache-dir /tmp/jax_cache "$@" > "$OUT/paper/$dir/$name.log" 2>&1
  echo "$(date +%T) $dir/$name: exit $?, $(( $(date +%s) - t )) s" | tee -a "$OUT/paper/queue.log"
}
export -f one
grep -v '^\s*\(#\|$\)' "${QUEUE:?QUEUE: a queue file}" \
  | setsid xargs -P "${JOBS:-8}" -L 1 bash -c 'one "$@"' _ &
q=$!
( sleep "${QUEUE_S:-540}"; kill -TERM -- -"$q" 2>/dev/null; sleep 5; kill -KILL -- -"$q" 2>/dev/null ) &
killer=$!
wait "$q"; echo "queue: exit $?"
kill "$killer" 2>/dev/null
kill "$packer" 2>/dev/null
for d in "$OUT"/paper/*/; do
  python3 scripts/reproduce_paper.py --out "$d" --tables-only > "$d/tables.log" 2>&1 || echo "tables $d failed"
done
pack
cat "$OUT/paper/queue.log" 2>/dev/null
