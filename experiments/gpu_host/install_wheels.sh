#!/usr/bin/env bash
# On the offline GPU host: install the prepared wheels into /tmp/site and rbmc itself (no deps:
# the host's JAX is used as is), then print what JAX sees. Source it to keep PYTHONPATH:
#   source experiments/gpu_host/install_wheels.sh [DEST=.whl]
dest="${1:-.whl}"
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site "$dest"/*.whl
export PYTHONPATH="/tmp/site:$(pwd)${PYTHONPATH:+:$PYTHONPATH}"
export MUJOCO_GL=disable  # never renders here; egl needs libEGL, which the GPU hosts lack
python3 -c "import jax, mujoco, cvxpy, rbmc; print('jax', jax.__version__, jax.devices(), 'mujoco', mujoco.__version__)"
