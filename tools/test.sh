#!/usr/bin/env bash
# Test suite: set up if needed, then pytest. Extra arguments go to pytest.
# The suite runs in pytest-xdist workers, one per core (DESCLOC_TEST_WORKERS: a number, or 0
# for one process): the tests that share an expensive session fixture run on the same worker,
# the longest groups first (tests/fixtures/suite_plan.py; --no-loadscope-reorder keeps that
# order), and the libraries' own thread pools (OpenMP, OpenBLAS, MKL) keep to one thread each
# unless set, so that the workers do not oversubscribe the cores; the code's own thread
# counts (COLMAP's, the forest's, the stereo's) are unchanged. docs/development.md has the
# timings. `-m "not slow"` is the quick loop (no reconstruction, rendering or workflow run).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/tools/setup.sh"
cd "$ROOT"
workers="${DESCLOC_TEST_WORKERS:-$(nproc)}"
if [ "$workers" = 0 ]; then
  exec pytest "$@"
fi
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
export MKL_NUM_THREADS="${MKL_NUM_THREADS:-1}"
exec pytest -n "$workers" --dist loadgroup --no-loadscope-reorder "$@"
