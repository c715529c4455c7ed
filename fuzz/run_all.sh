#!/usr/bin/env bash
# Fuzzes every target in turn for SECONDS seconds each (default 300: an hour over the 12
# targets), niced, one at a time, then prints one summary line per target: executions, seconds,
# coverage (libFuzzer's `cov` and `ft`), corpus size and whether it found anything.
# New inputs go to fuzz/runs/<target>/ (the seeds in fuzz/corpus/<target>/ are read, not
# changed); logs to fuzz/runs/logs/<target>.log; findings to fuzz/artifacts/<target>/.
#
# Usage (from the repository root or fuzz/): fuzz/run_all.sh [SECONDS] [TARGET...]
set -uo pipefail
cd "$(dirname "$0")"
seconds=${1:-300}
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  mapfile -t targets < <(cargo +nightly fuzz list)
fi
# Targets built without debug assertions (`-O`, in their own target folder, since the flags
# differ): `las` reaches the `laz` crate's decoder, whose `debug_assert!(sym < (1 << 16))`
# (laz 0.13, decoders.rs) fires on corrupt arithmetic-coded data. Release builds, which users
# run, have no such assertion: there the decoder returns garbage, which our reader then reports
# or reads as points (README.md, "Findings"). Our own code keeps its assertions in every other
# target.
no_debug_assertions=(las)
# Built once, then the binaries are run: edits made while it fuzzes do not rebuild them.
host="$(rustc +nightly -vV | sed -n 's/^host: //p')"
bin="target/$host/release"
bin_nda="target/no-debug-assertions/$host/release"
nice -n 15 cargo +nightly fuzz build || exit 2
for t in "${no_debug_assertions[@]}"; do
  nice -n 15 cargo +nightly fuzz build -O --target-dir target/no-debug-assertions "$t" || exit 2
done
mkdir -p runs/logs
for t in "${targets[@]}"; do
  mkdir -p "runs/$t" "artifacts/$t"
  exe="$bin/$t"
  [[ " ${no_debug_assertions[*]} " == *" $t "* ]] && exe="$bin_nda/$t"
  nice -n 15 "$exe" "runs/$t" "corpus/$t" -artifact_prefix="artifacts/$t/" \
    -max_total_time="$seconds" -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 \
    > "runs/logs/$t.log" 2>&1
  status=$?
  done_line=$(grep -E '^#[0-9]+[[:space:]]+DONE' "runs/logs/$t.log" | tail -1)
  execs=$(grep -E '^stat::number_of_executed_units' "runs/logs/$t.log" | awk '{print $2}')
  secs=$(grep -E 'Done [0-9]+ runs in' "runs/logs/$t.log" | sed -E 's/.*in ([0-9]+) second.*/\1/')
  found=$(ls "artifacts/$t" 2>/dev/null | wc -l)
  echo "$t: exit $status, ${execs:-?} executions in ${secs:-?} s, ${done_line#*DONE}, findings: $found"
done
