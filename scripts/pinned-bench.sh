#!/usr/bin/env bash
# A study at one commit that may take more than one session (the medium reference: ~7 h on 2
# cores): `scripts/pinned-bench.sh COMMIT [BENCH]` runs `harness bench run` for
# configs/bench/BENCH.toml (default medium) in a detached worktree of COMMIT beside this checkout
# (../BENCH-COMMIT), with a copy of the harness built from it (bin/harness there). Later
# commits on this checkout change nothing in it; rerun the same command to resume. Its results
# and data stay in that worktree (results/BENCH/, data/); its log is run.log there. Needs this
# checkout's venv (`make setup`).
set -euo pipefail
commit=${1:?usage: scripts/pinned-bench.sh COMMIT [BENCH]}
bench=${2:-medium}
repo=$(cd "$(dirname "$0")/.." && pwd)
dir=$(dirname "$repo")/$bench-$commit
[ -x "$repo/.venv/bin/python" ] || { echo "$repo/.venv: missing; run make setup" >&2; exit 1; }
[ -d "$dir" ] || git -C "$repo" worktree add --detach "$dir" "$commit"
cd "$dir"
ln -sfn "$(readlink -f "$repo/.venv")" .venv
export PYO3_PYTHON=$PWD/.venv/bin/python CMAKE=$PWD/.venv/bin/cmake LIBTORCH_USE_PYTORCH=1
export PATH=$PWD/.venv/bin:$PATH HGBENCH_PYTHON_DIR=$PWD/generator/python
export HGBENCH_CACHE_DIR=${HGBENCH_CACHE_DIR:-$repo/.cache/taichi}
if [ ! -x bin/harness ]; then
  target=${CARGO_TARGET_DIR:-$repo/target}
  CARGO_TARGET_DIR=$target cargo build --release -p harness
  mkdir -p bin
  cp "$target/release/harness" bin/harness
fi
echo "== $(date -u) at $(git rev-parse HEAD)" >> run.log
bin/harness bench run --config "configs/bench/$bench.toml" --jobs "$(nproc)" >> run.log 2>&1
