#!/usr/bin/env bash
# GPU check: the CAB likelihood benchmark, the peers' benchmark, the vmapped 30-realisation
# CAB fit (batch_size=0: all realisations in one vmapped BFGS loop) and the whole chain at the
# quick size (bench_pipeline.py --quick, its JSON to $OUT when set), with timings printed.
# Runs as is on a lent device machine (or on CPU, slowly):
#     bash benchmarks/gpu_check.sh [--quick]
# --quick: reduced sizes (likelihood --quick, peers 100 x 100 with 8 vmapped sets, a tiny CAB
# mock). PYTHON defaults to .venv/bin/python, else python3. Each step is timed by `time`.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-$( [ -x .venv/bin/python ] && echo .venv/bin/python || echo python3 )}"
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
QUICK=0; [ "${1:-}" = "--quick" ] && QUICK=1
"$PY" -c "import jax; print('jax', jax.__version__, jax.devices())"
if [ "$QUICK" = 1 ]; then
  time "$PY" benchmarks/bench_likelihood.py --quick
  time "$PY" benchmarks/bench_peers.py --n-pix 100 --n-vmap 8 --repeats 3
  time "$PY" benchmarks/bench_cab_fit.py --tiny --batch-size 0 --no-lenstronomy
else
  time "$PY" benchmarks/bench_likelihood.py
  time "$PY" benchmarks/bench_peers.py
  time "$PY" benchmarks/bench_cab_fit.py --n-real 30 --batch-size 0 --no-lenstronomy
fi
time "$PY" benchmarks/bench_pipeline.py --quick ${OUT:+--json "$OUT/bench_pipeline_quick.json"}
