#!/usr/bin/env bash
# Builds the fleet with profile-guided optimisation (PGO) into target/pgo/release/: an
# instrumented build runs the fleet's own workloads (lockstep runs of paper-3 and paper-7 with
# each controller, `fleet bench scale` at 8 `all` and 64 `range` with its raw loop), then the
# release build is made again with those profiles, so that LLVM lays the hot path's code out
# together. Results are the same as the plain build's, byte for byte (PGO changes no
# floating-point arithmetic); only the speed differs (docs/benchmarks.md, "Profile-guided
# build").
#
#   scripts/pgo.sh                            # about 7 minutes on 2 cores
#   target/pgo/release/fleet run              # then use it like target/release/fleet
#
# Needs rustup's llvm-tools component (for llvm-profdata matching rustc's LLVM); the script
# adds it if it is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
GEN=target/pgo-gen
USE=target/pgo
DATA=$ROOT/target/pgo-data

host=$(rustc -vV | sed -n 's/^host: //p')
profdata=$(rustc --print sysroot)/lib/rustlib/$host/bin/llvm-profdata
if [ ! -x "$profdata" ]; then
  rustup component add llvm-tools
fi

rm -rf "$DATA"
mkdir -p "$DATA"
RUSTFLAGS="-Cprofile-generate=$DATA" \
  cargo build --release --workspace --locked --quiet --target-dir "$GEN"

F=$GEN/release/fleet
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# The training runs: what users run most, and the raw loop the benchmarks compare with.
for s in paper-3 paper-7; do
  for c in nm-ssc esc gradient; do
    "$F" run "$s" --controller "$c" --out "$work/$s-$c" --quiet
  done
done
"$F" bench scale --topology all --robots 8 --rounds 1 --duration 20 > /dev/null
"$F" bench scale --topology range --robots 64 --rounds 1 --duration 3 > /dev/null

# Merged outside $DATA, so that the merge does not read its own output.
"$profdata" merge -o "$work/merged.profdata" "$DATA"
mv "$work/merged.profdata" "$DATA/merged.profdata"
RUSTFLAGS="-Cprofile-use=$DATA/merged.profdata" \
  cargo build --release --workspace --locked --quiet --target-dir "$USE"
echo "built $USE/release/fleet (and its processes beside it)"
