#!/usr/bin/env bash
# grip's MPPI against PyTorch (CPU) and pytorch_mppi on the same weights,
# in one run on this machine; results in target/peers/peers.{md,json}.
#   crates/rollout/peers/compare.sh [--quick]
# The peers go into a scratch venv (PEERS_VENV, default target/peers-venv;
# PyPI's torch wheel brings its CUDA libraries: ~6 GB, ~2 min here).
set -euo pipefail
cd "$(dirname "$0")/../../.."
venv=${PEERS_VENV:-target/peers-venv}
out=${PEERS_OUT:-target/peers}

cargo build --release -p grip-rollout --example mppi_peers
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/pip" install -q torch==2.15.0 pytorch-mppi==0.9.1 safetensors numpy
exec "$venv/bin/python" crates/rollout/peers/compare.py --grip target/release/examples/mppi_peers --out "$out" "$@"
