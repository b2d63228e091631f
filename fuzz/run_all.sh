#!/usr/bin/env bash
# Runs every fuzz target for SECONDS_PER_TARGET (default 600) seconds, one after the
# other, niced, with a log per target in fuzz/logs/. Seeds the rtdc_open corpus
# with the shared real files and the synthetic seeds (copied, never committed).
#   bash fuzz/run_all.sh [TARGET ...]
set -u
cd "$(dirname "$0")/.."
T=${SECONDS_PER_TARGET:-600}
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(rtdc_open proto_decode tsv_read trace_mask features_contour config_parse)
export RUSTC_BOOTSTRAP=1
mkdir -p fuzz/logs
for t in "${targets[@]}"; do
  mkdir -p "fuzz/corpus/$t"
  extra=()
  case $t in
    rtdc_open)
      cp -f /work/shared/data/rtdc/*.rtdc "fuzz/corpus/$t/" 2>/dev/null || true
      cargo run -q --example fuzz_seeds_rtdc -- "fuzz/corpus/$t" >/dev/null
      extra=(-timeout=30) ;;
    proto_decode) extra=(-max_len=16500) ;;
    config_parse) cp -f deploy/scenes/*.toml "fuzz/corpus/$t/" ;;
  esac
  nice -n 19 cargo fuzz build "$t" >"fuzz/logs/$t.build.log" 2>&1
  echo "$(date -u +%FT%TZ) start $t" >>fuzz/logs/runs.txt
  nice -n 19 cargo fuzz run "$t" -- -max_total_time="$T" -rss_limit_mb=2048 "${extra[@]}" >"fuzz/logs/$t.log" 2>&1
  rc=$?
  echo "$(date -u +%FT%TZ) end $t rc=$rc $(grep -a 'DONE' "fuzz/logs/$t.log" | tail -1)" >>fuzz/logs/runs.txt
done
