#!/usr/bin/env bash
# One call on an offline GPU node: the bench/bench_scale.py sweep of both tasks, into $OUT.
#   GRASP="64 256 1024 4096" PICKPLACE="16 64 256 1024" bash scripts/device_bench.sh
# Every (task, S) point is its own process, so their compilations (minutes each) run on the
# host's cores at the same time; the timed calls take turns on the GPU (bench_scale --lock).
# C MuJoCo's native throughput is measured last, alone, on all cores, at NATIVE sessions
# (those processes compile beside the others and wait for them before timing C MuJoCo).
# Logs go to $BENCH (default /tmp/bench); $OUT gets bench_table.md and bench.tar.gz (the logs
# and JSON rows), packed every 30 s so a call that runs out of time still returns them.
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/device}
B=${BENCH:-/tmp/bench}
mkdir -p "$OUT" "$B"
source scripts/device_env.sh
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader 2>/dev/null
pack() { tar czf "$OUT/bench.tar.gz.tmp" -C "$(dirname "$B")" "$(basename "$B")" && mv "$OUT/bench.tar.gz.tmp" "$OUT/bench.tar.gz"; }
( while sleep 30; do pack; done ) &
packer=$!
t0=$(date +%s)
pids=() native=()
for task in grasp pickplace; do
  if [ "$task" = grasp ]; then points=${GRASP:-64 256 1024 4096}; else points=${PICKPLACE:-16 64 256 1024}; fi
  for s in $points; do
    python3 bench/bench_scale.py --tasks "$task" --sessions "$s" --no-native --lock /tmp/bench.lock ${SET:+--set $SET} ${MODES:+--modes $MODES} \
      --json "$B/${task}_$s.jsonl" > "$B/${task}_$s.log" 2>&1 &
    pids+=($!)
  done
done
rm -f "$B/points_done"
for task in grasp pickplace; do  # compiles with the others; times C MuJoCo once they are done
  python3 bench/bench_scale.py --tasks "$task" --sessions "${NATIVE:-16}" --modes fused --lock /tmp/bench.lock \
    --wait-for "$B/points_done" ${SET:+--set $SET} --json "$B/native_$task.jsonl" > "$B/native_$task.log" 2>&1 &
  native+=($!)
done
wait "${pids[@]}"
echo "parallel points: $(( $(date +%s) - t0 )) s"
touch "$B/points_done"
wait "${native[@]}"
echo "all: $(( $(date +%s) - t0 )) s"
tail -n 2 "$B"/*.log
python3 bench/bench_scale.py --table "$B"/*.jsonl | tee "$OUT/bench_table.md"
kill $packer 2>/dev/null
pack
