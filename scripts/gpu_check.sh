#!/usr/bin/env bash
# One short run of every trainer and the tabletop evaluator on CUDA, with throughput (scripts/gpu_check.py).
# Needs a CUDA build of torch 2.13 in .venv (the Makefile installs the CPU wheel; on a GPU machine:
# .venv/bin/pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cu130).
set -euo pipefail
cd "$(dirname "$0")/.."
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
.venv/bin/python -c "import torch, sys; sys.exit(0 if torch.cuda.is_available() else 'no CUDA device visible to torch ' + torch.__version__)"
exec .venv/bin/python scripts/gpu_check.py --device "${DEVICE:-cuda}" --steps "${STEPS:-20}" --json "${OUT:-gpu_check.json}"
