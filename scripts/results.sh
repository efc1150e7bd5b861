#!/usr/bin/env bash
# Regenerates the measured tables of docs/results.md: 100 seeds of paper-3 and of paper-7 for
# every configuration the issue asks for, each a `fleet sweep`, then one table per scenario.
#
#   scripts/results.sh                 # all of it (about 45 minutes on 2 cores with 38 files; more now)
#   SEEDS=1..10 UNTUNED_SEEDS=1..5 scripts/results.sh     # a quick look
#   UNTUNED="tilted-5 low-lamp-7" scripts/results.sh      # only these untuned scenarios
#   ONLY=gradient scripts/results.sh   # only the configurations whose name starts so
#
# With UNTUNED set, the paper sweeps are skipped and only the listed scenarios are swept; the
# tables are built from every sweep in $OUT, so the others come from the previous full run —
# which is right only if the controllers have not changed since. The same holds for ONLY: the
# other configurations' rows come from the previous run, right only if their controller's
# runs are unchanged (a change to gradient alone leaves nm-ssc's and esc's runs as they were:
# check a few trajectories byte for byte before relying on that).
#
# The sweeps land in $OUT (default runs/results); docs/results.md is rewritten between its
# "results:begin" and "results:end" markers, the discussion around them is left alone.
# Each run keeps summary.json and trajectory.csv (for diagnosis), not run.mcap: a full
# generation's MCAP files came to 28 GB.
set -euo pipefail
cd "$(dirname "$0")/.."
SEEDS=${SEEDS:-1..100}
OUT=${OUT:-runs/results}
cargo build --release --workspace --quiet
F=target/release/fleet

# One byzantine robot lying "fixed", far from the source (SPEC §5): robot 2 of either team.
LIAR='faults=[{kind="byzantine", robot=2, from_s=0.0, lie="fixed", value=[2.0, -2.0], light_value=10.0}]'

# Whether configuration $1 is among those ONLY asks for (all of them without it).
wanted() { case $1 in "${ONLY:-}"*) return 0 ;; esac; return 1; }

sweep() { # name scenario args...
  local name=$1 scen=$2
  shift 2
  wanted "$name" || return 0
  echo "sweep $scen $name" >&2
  "$F" sweep "$scen" --seeds "$SEEDS" --out "$OUT/$scen/$name" --quiet --no-mcap "$@"
}

PAPER="paper-3 paper-7"
if [ -n "${UNTUNED:-}" ]; then PAPER=""; fi
for scen in $PAPER; do
  sweep esc "$scen" --controller esc
  sweep nm-ssc "$scen" --controller nm-ssc
  sweep nm-ssc-no-nc "$scen" --controller nm-ssc --set controller.noise_cancellation=false
  sweep nm-ssc-liar-f1 "$scen" --controller nm-ssc --set "$LIAR" --set controller.resilience_f=1
  sweep nm-ssc-liar-f0 "$scen" --controller nm-ssc --set "$LIAR" --set controller.resilience_f=0
  sweep gradient "$scen" --controller gradient
  sweep gradient-liar-f1 "$scen" --controller gradient --set "$LIAR" --set controller.resilience_f=1
  sweep gradient-liar-f0 "$scen" --controller gradient --set "$LIAR" --set controller.resilience_f=0
done

# Scenarios the controllers were not tuned on (criterion 5): the first three were the
# development set of the controllers' generalisation (docs/results.md says how), the others
# were written and frozen before any controller ran on them (two, then three, then three, then
# four, four, three, four, four, four, four, four, four, four and four more).
UNTUNED_SEEDS=${UNTUNED_SEEDS:-1..20}
for scen in ${UNTUNED:-$(python3 scripts/results_table.py --names)}; do
  file=scenarios/$scen.toml
  usweep() { # name args...
    local name=$1
    shift
    wanted "$name" || return 0
    echo "sweep $scen $name" >&2
    "$F" sweep "$file" --seeds "$UNTUNED_SEEDS" --out "$OUT/$scen/$name" --quiet --no-mcap "$@"
  }
  usweep nm-ssc --controller nm-ssc
  usweep nm-ssc-no-nc --controller nm-ssc --set controller.noise_cancellation=false
  usweep nm-ssc-liar-f1 --controller nm-ssc --set "$LIAR" --set controller.resilience_f=1
  usweep nm-ssc-liar-f0 --controller nm-ssc --set "$LIAR" --set controller.resilience_f=0
  usweep gradient --controller gradient
  usweep gradient-liar-f1 --controller gradient --set "$LIAR" --set controller.resilience_f=1
  usweep gradient-liar-f0 --controller gradient --set "$LIAR" --set controller.resilience_f=0
done

python3 scripts/results_table.py "$OUT" docs/results.md "$SEEDS" "$UNTUNED_SEEDS"
