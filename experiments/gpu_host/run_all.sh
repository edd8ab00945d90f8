#!/usr/bin/env bash
# Every GPU measurement (issues 9, 19, 21; a few device calls). Usage, on the GPU host:
#   STEPS="geometry wrench tension mc grid agree physics workspace sim robust tests" bash experiments/gpu_host/run_all.sh OUT_DIR [STANCE_CACHE]
# "mc" runs the 1e6-trial Fig. 7 cold and warm (and an earlier revision's tree in .before/, if
# carried, cold); .before/ (an earlier tree: git archive REV rbmc experiments configs pyproject.toml |
# tar -x -C .before, the Monte-Carlo step runs its bench_mc.py; its
# revision in .before/REVISION) is measured beside this tree by "wrench", "tension", "mc", "grid" and
# "agree"; TENSION_ARGS replaces the tension step's sizes and dtypes; "grid" the 100-cell sweep of configs/bench/grid.toml (stances in
# runs/grid/stance-cache); "tests" runs the numerical cross-checks of the test suite on the GPU.
# Each step is time-boxed and writes its JSON into OUT_DIR even if a later step fails.
set -u
out="${1:?OUT_DIR}"; cache="${2:-runs/fig7/stance-cache}"
steps=" ${STEPS:-geometry wrench tension mc grid agree physics workspace sim robust tests} "
before=(); [ -d .before/rbmc ] && before=(--before .before)
source experiments/gpu_host/install_wheels.sh .whl
export RBMC_JAX_CACHE=/tmp/rbmc-jax-cache XLA_PYTHON_CLIENT_PREALLOCATE=false
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/gpu.txt"
step() { local t="$1"; shift; echo "== $* ($(date +%T))"; timeout "$t" "$@" 2>&1 | tail -25; }
want() { [[ "$steps" == *" $1 "* ]]; }
want geometry && step 150 python3 experiments/bench_geometry.py ${GEOMETRY_ARGS:-} --out "$out/geometry-gpu.json"
# wrench: this tree, and .before's kernels (if carried) on the same batches, same script
if want wrench; then
  step 120 python3 experiments/bench_wrench.py --sizes 1e5 1e6 --label "this tree" --out "$out/wrench-gpu.json"
  [ -d .before/rbmc ] && PYTHONPATH=".before:$PYTHONPATH" RBMC_GIT_COMMIT="$(cat .before/REVISION)" step 120 python3 experiments/bench_wrench.py --sizes 1e5 1e6 \
    --label "before: $(cat .before/REVISION 2>/dev/null)" --out "$out/wrench-gpu-before.json"
fi
# tension: this tree (lane compaction, auto on the GPU) against .before's planner in one run, if carried
want tension && step 500 python3 experiments/bench_tension.py ${TENSION_ARGS:---sizes 1000 10000 100000 1000000 --ref-count 100} \
  --chunk 1000000 "${before[@]}" --out "$out/tension-gpu.json"
# mc: this tree cold + warm and .before's cold + warm take ~250-450 s on one H100 (compile-bound;
# the host's compile speed varies between leases); give it a call of its own
want mc && step "${MC_TIMEOUT:-560}" python3 experiments/bench_mc.py --trials-total 1e6 --cache-dir "$cache" "${before[@]}" \
  --set evaluation.chunk_size=262144 --out "$out/mc-gpu.json"
want grid && step 300 python3 experiments/bench_grid.py --stances runs/grid/stance-cache "${before[@]}" \
  --out "$out/grid-gpu.json"
# agree: float32 on the GPU against float64 on its CPU, with the float64 re-check and without it
# (float32 alone), and float32 alone with .before's kernels (if carried)
if want agree; then
  step 150 python3 experiments/gpu_agreement.py --trials 250 --cache-dir "$cache" --out "$out/agreement-gpu.json"
  step 120 python3 experiments/gpu_agreement.py --trials 250 --cache-dir "$cache" --set evaluation.refine_band=0 \
    --out "$out/agreement-gpu-float32-alone.json"
  [ -d .before/rbmc ] && PYTHONPATH=".before:$PYTHONPATH" RBMC_GIT_COMMIT="$(cat .before/REVISION)" step 150 python3 experiments/gpu_agreement.py --trials 250 \
    --cache-dir "$cache" --set evaluation.refine_band=0 --out "$out/agreement-gpu-float32-alone-before.json"
fi
want physics && step 240 python3 experiments/physics_study.py --caves 10 --trials 1024 \
  --stances results/paper/physics_stances.json --note "one GPU (device lease), float32" --out "$out/physics.json"
want workspace && step 90 python3 experiments/bench_workspace.py --out "$out/workspace-gpu.json"
want sim && step 150 python3 experiments/bench_sim.py ${SIM_ARGS:-} --out "$out/sim-gpu.json"
# robust: the cost of one robust stance (issue 19), cold compilation cache of its own
want robust && RBMC_JAX_CACHE=/tmp/rbmc-jax-cache-robust step 200 python3 experiments/bench_robust.py --caves 3 \
  --note "one GPU (device lease)" --out "$out/robust-gpu.json"
want tests && step "${TESTS_TIMEOUT:-200}" python3 -m pytest -q -p no:cacheprovider --junitxml "$out/tests-gpu.xml" \
  ${TESTS:-tests/plan/test_tension.py tests/wrench tests/reliability/test_numerics.py}
ls -la "$out"
