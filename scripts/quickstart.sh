#!/usr/bin/env bash
# The main job on a fresh machine, with the embedded quickstart defaults:
# `genflow pipeline` collects the cross-embodiment pick-n-place dataset,
# trains the flow model, trains DrQ-v2 on the UR5 with the flow-shaped
# reward and evaluates it, then writes runs/quickstart/report.md. Every
# stage resumes, so an interrupted run started again goes on.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/setup.sh
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/genflow/target}"
cargo build --release --locked
genflow="$CARGO_TARGET_DIR/release/genflow"
out="${1:-runs/quickstart}"
"$genflow" pipeline --out "$out"
echo "report: $out/report.md"
