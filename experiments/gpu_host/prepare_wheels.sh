#!/usr/bin/env bash
# Prepare the wheels rbmc needs on an offline GPU host that already has Python 3.12, JAX (CUDA),
# numpy, scipy, pyarrow, rich, tqdm, absl-py and etils (the device image), but not mujoco, MJX,
# cvxpy and its solvers, or pydantic. Rerun is not needed there: evaluation never imports it. Nor is
# numba (its llvmlite wheel alone is ~42 MB, past the carry limit with these): only the exact
# stance search imports it, when a search starts, and GPU runs read their stances from the
# carried stance cache.
#
#   bash experiments/gpu_host/prepare_wheels.sh [DEST=.whl]     # here, with internet
#   bash experiments/gpu_host/install_wheels.sh [DEST=.whl]     # there (offline), then run rbmc
set -euo pipefail
dest="${1:-.whl}"
mkdir -p "$dest"
py="${PYVER:-3.12}"
pkgs=(
  "mujoco==3.17.0" "mujoco-mjx==3.17.0" "glfw" "pyopengl" "trimesh"
  "cvxpy==1.9.3" "highspy==1.16.0" "clarabel==0.11.1" "osqp==1.1.3" "qdldl==0.1.9.post1"
  "pydantic==2.13.4" "pydantic-core==2.46.4" "annotated-types" "typing-inspection"
  # the test suite's numerical cross-checks on the GPU (run_all.sh step "tests")
  "pytest" "pluggy" "iniconfig" "packaging" "pygments" "hypothesis" "sortedcontainers" "attrs" "mpmath"
)
for p in "${pkgs[@]}"; do
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version "$py" --implementation cp \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
    --platform manylinux2014_x86_64 --platform manylinux1_x86_64 --platform any -d "$dest" "$p"
done
du -sh "$dest"
