#!/usr/bin/env bash
# The speed-up from the second thread, in pairs: every sample evaluated at 1 and at 2 threads back
# to back, in alternating order, by mdreg-eval-threads-bench (built here; it exits 1 if any pair's
# estimates differ). A shared VM drifts by 10-20 % within minutes; paired samples cancel most of it.
#   tools/bench/eval/threads.sh CATALOGUE [--threads-a N] [--threads-b M] [--config F] [--scene S]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../../.." && pwd)
[ $# -ge 1 ] || { echo "usage: $0 CATALOGUE [mdreg-eval-threads-bench options]" >&2; exit 2; }
CAT=$1
shift
cmake --build "$ROOT/build" --target mdreg-eval-threads-bench >/dev/null
echo "$(nproc) cores; $(uptime)"
"$ROOT/build/bin/mdreg-eval-threads-bench" --catalogue "$CAT" "$@"
echo "$(uptime)"
