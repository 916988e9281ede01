#!/usr/bin/env bash
# Runs every fuzz target for a bounded time, then minimises its corpus.
#
#   fuzz/run.sh [SECONDS_PER_TARGET] [TARGET...]     (default 60 s, every target)
#
# Needs cargo-fuzz (`cargo install cargo-fuzz`) and a nightly toolchain; without
# nightly it uses the stable one with RUSTC_BOOTSTRAP=1 (what libFuzzer's
# sanitizer flags need), and says so. New inputs go to fuzz/corpus/<target>/ (commit
# them: tests/tests/fuzz_corpus.rs replays them on stable); a crash leaves its
# input in fuzz/artifacts/<target>/ and stops the script with its status.
set -euo pipefail
cd "$(dirname "$0")"
seconds=${1:-60}
shift || true
targets=("$@")
if [[ ${#targets[@]} -eq 0 ]]; then
  mapfile -t targets < <(ls fuzz_targets | sed 's/\.rs$//')
fi
if ! command -v cargo-fuzz >/dev/null; then
  echo "run.sh: cargo-fuzz is not installed (cargo install cargo-fuzz)" >&2
  exit 2
fi
if rustup toolchain list 2>/dev/null | grep -q '^nightly'; then
  fuzz=(cargo +nightly fuzz)
else
  echo "run.sh: no nightly toolchain: using stable with RUSTC_BOOTSTRAP=1" >&2
  export RUSTC_BOOTSTRAP=1
  fuzz=(cargo fuzz)
fi
"${fuzz[@]}" build -O
for t in "${targets[@]}"; do
  echo "== $t: ${seconds} s"
  "${fuzz[@]}" run -O "$t" -- -max_total_time="$seconds" -print_final_stats=1 2>&1 \
    | grep -E '^(stat::number_of_executed_units|stat::peak_rss_mb|stat::new_units_added|==[0-9]+==|SUMMARY|Done)' || true
  "${fuzz[@]}" cmin -O "$t" >/dev/null 2>&1
  echo "   corpus: $(ls "corpus/$t" | wc -l) inputs after cmin"
done
