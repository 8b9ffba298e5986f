#!/usr/bin/env bash
# The main job on a fresh machine, with the embedded quickstart defaults.
# Until the full pipeline lands, it checks the first task on both of its
# robots (scripted expert vs random actions), renders one expert episode,
# collects the quickstart object-flow dataset and draws one episode's flow,
# then trains, evaluates and samples the flow model.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/setup.sh
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/genflow/target}"
cargo build --release --locked
genflow="$CARGO_TARGET_DIR/release/genflow"
out="${1:-runs/quickstart}"
mkdir -p "$out"
for robot in sphere ur5; do
  "$genflow" envs check --task pick-n-place --robot "$robot" --episodes 20
  "$genflow" envs check --task pick-n-place --robot "$robot" --episodes 10 --policy random
  "$genflow" render --task pick-n-place --robot "$robot" --seed 0 --size 256 --out "$out/pick-n-place-$robot.gif"
done
"$genflow" bench sim --task pick-n-place --robot ur5 --seconds 2
# The object-flow dataset of the quickstart config (resumes if interrupted).
"$genflow" collect --out "$out/dataset"
"$genflow" render --dataset "$out/dataset" --episode 0 --out "$out/flow-0.png"
"$genflow" render --dataset "$out/dataset" --episode 0 --out "$out/flow-0.gif"
# The flow model on that dataset (about 16 minutes on 2 cores; resumes if interrupted),
# its held-out evaluation, and one generated flow.
"$genflow" train-flow --dataset "$out/dataset" --out "$out/flow-model"
"$genflow" eval flow --checkpoint "$out/flow-model" --dataset "$out/dataset"
"$genflow" generate --checkpoint "$out/flow-model" --task pick-n-place --robot ur5 --seed 7 --out "$out/generated.npz"
echo "GIFs, flow pictures, the dataset and the flow model in $out/"
