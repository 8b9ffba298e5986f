#!/usr/bin/env bash
# The paper's main table, cell by cell: for each task a pipeline (collect,
# train-flow, train-rl with the genflow reward, eval on held-out starts),
# then the baselines' train-rl with the same flow model (their observation
# carries the same generated flow; only the reward differs) and their eval;
# at the end `genflow report`. Every step resumes, so the script can be started
# again after a kill and goes on where it stopped.
#
#   bash scripts/paper_table.sh [OUT]        (default runs/paper)
#
# Environment:
#   TASKS     tasks to run (default: the five Meta-World tasks)
#   BASELINES rewards beside genflow (default: sparse task-dense)
#   SEEDS     seeds per cell (default: 0)
#   JOBS      jobs at a time (default 1; each job is one task's pipeline and its baselines, in turn)
#   EPISODES  held-out evaluation episodes for the baselines and the noise sweep (default 20, as the pipeline's)
#   SWEEP_TASKS  tasks whose genflow run is also evaluated with the paper's four
#             noise settings on the generated flow (`eval --sweep noise`; default:
#             the five Im2Flow2Act tasks, as in the paper; empty: none)
#   GENFLOW_BIN  a genflow binary to use instead of building one (e.g. a copy, so
#             that rebuilding the checkout during the runs cannot change them)
#
# Each task's sizes are in configs/tasks/<task>.yaml (the quickstart's, for 2
# CPU cores); docs/results.md gives the figures this produced and the time
# each run took.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
out="${1:-runs/paper}"
tasks="${TASKS:-assembly coffee-push door-close lever-pull stick-pull}"
baselines="${BASELINES:-sparse task-dense}"
seeds="${SEEDS:-0}"
jobs="${JOBS:-1}"
episodes="${EPISODES:-20}"
sweep_tasks="${SWEEP_TASKS-pick-n-place pouring opening folding pivoting}"

bash scripts/setup.sh
if [ -n "${GENFLOW_BIN:-}" ]; then
    bin="$GENFLOW_BIN"
else
    export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/genflow/target}"
    cargo build --release --locked
    bin="$CARGO_TARGET_DIR/release/genflow"
fi
export LD_LIBRARY_PATH="$root/.deps/mujoco/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
mkdir -p "$out"

# One line per job; xargs runs JOBS of them at a time, each logging to its own
# file. Logs are appended to, so a resumed job keeps what its first start printed
# (collect's and train-flow's times are only in the first start's lines).
run_jobs() {
    xargs -P "$jobs" -I{} bash -c '{}'
}

# One job per task and seed: the pipeline (the genflow cell; seed 0 in OUT/TASK,
# others in OUT/TASK-sS), then each baseline at the same seed with that
# pipeline's flow model. A job waits on no other job, so none idles on another task.
for t in $tasks; do
    for s in $seeds; do
        dir="$out/$t"; [ "$s" = 0 ] || dir="$out/$t-s$s"
        job="'$bin' pipeline --config configs/tasks/$t.yaml --set seed=$s --out '$dir' >> '$dir.log' 2>&1 && ( true"
        # The sweep's first row is the run's own setting, on the same starts as the pipeline's eval.
        case " $sweep_tasks " in *" $t "*) job="$job; '$bin' eval --checkpoint '$dir/rl' --sweep noise --episodes $episodes >> '$dir-noise.log' 2>&1" ;; esac
        for b in $baselines; do
            bdir="$out/$t-$b"; [ "$s" = 0 ] || bdir="$out/$t-$b-s$s"
            job="$job; '$bin' train-rl --config configs/tasks/$t.yaml --reward $b --seed $s --flow-checkpoint '$dir/flow-model' --out '$bdir' >> '$bdir.log' 2>&1 && '$bin' eval --checkpoint '$bdir' --episodes $episodes >> '$bdir.log' 2>&1"
        done
        echo "$job )"
    done
done | run_jobs

"$bin" report --runs "$out"
