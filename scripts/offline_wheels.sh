#!/usr/bin/env bash
# Prepare an offline GPU node for pi2jax.
#
#   scripts/offline_wheels.sh download [DIR]   # on a machine with network: fetch the wheels the
#                                              # GPU node lacks, for the versions in constraints.txt
#   scripts/offline_wheels.sh install  [DIR]   # on the GPU node, without network: install them
#
# The GPU node is assumed to have CUDA JAX, optax, orbax-checkpoint, numpy, scipy, pyyaml,
# matplotlib and tqdm already (as the usual CUDA images do); what it lacks is MuJoCo and MJX.
# PYVER (default 3.12) selects the node's Python version; TARGET (default: none, i.e. the
# node's site-packages) installs into a folder instead, to put on PYTHONPATH.
set -euo pipefail
cd "$(dirname "$0")/.."
mode=${1:-}
dir=${2:-.whl}
pin() { sed -n "s/^$1==\(.*\)$/\1/p" constraints.txt | head -1; }
MUJOCO=$(pin mujoco)
MJX=$(pin mujoco-mjx)
case "$mode" in
  download)
    python3 -m pip download --no-deps --only-binary=:all: \
      --python-version "${PYVER:-3.12}" --implementation cp \
      --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 \
      --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 --platform any \
      -d "$dir" "mujoco==$MUJOCO" "mujoco-core==$MUJOCO" "mujoco-studio==$MUJOCO" "mujoco-mjx==$MJX" trimesh glfw pyopengl
    echo "wheels for mujoco==$MUJOCO, mujoco-mjx==$MJX in $dir; copy the folder to the GPU node"
    ;;
  install)
    args=(--no-index --no-deps --no-compile --no-cache-dir --upgrade)
    if [ -n "${TARGET:-}" ]; then args+=(--target "$TARGET"); fi
    python3 -m pip install -q "${args[@]}" "$dir"/*.whl
    PYTHONPATH="${TARGET:+$TARGET:}${PYTHONPATH:-}" python3 - <<'PY'
import jax, mujoco
from mujoco import mjx  # noqa: F401
print("mujoco", mujoco.__version__, "| jax", jax.__version__, "| devices", jax.devices())
PY
    ;;
  *)
    sed -n '2,12p' "$0"; exit 2 ;;
esac
