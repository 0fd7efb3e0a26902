#!/usr/bin/env bash
# Training throughput of the issue-15 workloads at 1 and 20 vmapped seeds on an accelerator.
#
#   bash benchmarks/device_check.sh            # from the repository root, on the GPU machine
#
# Needs a Python with macmarl and a CUDA jax (pip install -e '.[cuda]'); set PYTHON to pick it
# (default: .venv/bin/python if present, else python). Results: one JSON line per row in
# $OUT/device_check.jsonl (OUT defaults to ./device_check_out) and the markdown tables on stdout.
# Short on purpose (2 timed chunks of 10 iterations per row, Overcooked last because it compiles
# longest); MAX_S (default 480) bounds each workload so one slow row cannot eat the whole lease.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-$( [ -x .venv/bin/python ] && echo .venv/bin/python || echo python )}
OUT=${OUT:-./device_check_out}
MAX_S=${MAX_S:-480}
mkdir -p "$OUT"
export PYTHONPATH="$PWD/src:$PWD/benchmarks${PYTHONPATH:+:$PYTHONPATH}"
export XLA_PYTHON_CLIENT_PREALLOCATE=false   # 20-seed states are small; do not grab the whole GPU
"$PYTHON" - <<'PY'
import jax
devs = jax.devices()
print("jax", jax.__version__, "devices", devs)
if devs[0].platform == "cpu":
    raise SystemExit("device_check: jax sees no accelerator (install jax[cuda12]: pip install -e '.[cuda]')")
PY
nvidia-smi --query-gpu=name,memory.total,utilization.gpu --format=csv || true
for w in box-pushing-6x6:mac-iaicc warehouse-a:mac-iaicc box-pushing-8x8:mac-dec-q overcooked-a:mac-iaicc; do
  echo "== $w"
  timeout "$MAX_S" "$PYTHON" benchmarks/train_throughput.py --workloads "$w" --seeds 1 20 --chunk 10 --chunks 2 \
      --jsonl "$OUT/device_check.jsonl" || echo "device_check: $w failed or ran past ${MAX_S}s (exit $?)"
done
