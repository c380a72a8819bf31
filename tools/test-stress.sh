#!/usr/bin/env bash
# `make test-stress`: `make test` on a fresh clone of HEAD, with two
# CPU-bound processes beside it that this script starts and stops itself, RUNS times in a
# row (default 3); it stops at the first run that fails. Uncommitted changes are not in the
# clone. The clone and its venv live in a temporary directory removed on the way out.
set -euo pipefail
runs=${RUNS:-3}
source_repo=$(git -C "$(dirname "$0")" rev-parse --show-toplevel)
work=$(mktemp -d "${TMPDIR:-/tmp}/exo-stress.XXXXXX")
hogs=()
cleanup() {
    if ((${#hogs[@]})); then kill "${hogs[@]}" 2>/dev/null || true; fi
    rm -rf "$work"
}
trap cleanup EXIT
git clone --quiet "$source_repo" "$work/clone"
cd "$work/clone"
echo "test-stress: $(git log --oneline -1) in $work/clone"
make setup
for _ in 1 2; do
    python3 -c 'while True: pass' &
    hogs+=($!)
done
echo "test-stress: two CPU-bound processes running (pids ${hogs[*]})"
for run in $(seq 1 "$runs"); do
    echo "test-stress: run $run of $runs"
    if ! make test; then
        echo "test-stress: run $run of $runs failed"
        exit 1
    fi
done
echo "test-stress: $runs of $runs runs passed"
