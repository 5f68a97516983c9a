#!/usr/bin/env bash
# The CUDA path in one run of under ten minutes (issue 13): the model benchmark on the GPU (HGN in
# f32 and bf16, HGN-small, GNS; inference and training ms, memory, each stage's profile), then a
# short training run of HGN in each precision with its learning curve against wall time.
# Run it as `make gpu-check` (which builds, makes the quick datasets and sets the environment)
# on a machine with a CUDA GPU; the venv's torch is a CUDA build. Results: results/gpu/.
set -euo pipefail
cd "$(dirname "$0")/.."
harness="${CARGO_TARGET_DIR:-target}/release/harness"
out=results/gpu
mkdir -p "$out"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$out/gpu.csv"
"$harness" bench models --device cuda --obstacles data/quick --no-obstacles data/quick-no-obstacles \
  --scenes 3 --seconds-per-phase 15 --out "$out/models"
for model in hgn hgn-bf16; do
  rm -rf "$out/train-$model"
  "$harness" train --config "configs/model/$model.toml" --budget configs/train/gpu-check.toml \
    --dataset data/quick --out "$out/train-$model" --device cuda
done
echo
cat "$out/models/models.md"
for model in hgn hgn-bf16; do
  echo
  echo "$model: step, validation one-step MSE, validation rollout MSE, seconds, steps/s (log.csv)"
  cut -d, -f1,5,7,9,10 "$out/train-$model/log.csv" | column -s, -t
done
