#!/usr/bin/env bash
# Run every fuzz target for SECONDS each (default 600 = 10 minutes), one after the other, with
# seeds made from the project's own examples (and the real ARIS sample when ../shared/data is
# there). Not part of CI. Needs `cargo install cargo-fuzz`; the stable toolchain is enough
# (RUSTC_BOOTSTRAP lets it take the sanitizer flags).
#
#   tests/fuzz/run.sh            # all four targets, 10 minutes each
#   SECONDS_EACH=60 tests/fuzz/run.sh wav aris
#
# A crash is written to tests/fuzz/artifacts/<target>/; copy it into
# tests/fuzz/regressions/<target>/ once fixed: `cargo test` replays every file there
# (tests/api/fuzz_regressions.rs). The summary of the last run goes to tests/fuzz/last-run.txt.
set -euo pipefail
cd "$(dirname "$0")"
root=$(cd ../.. && pwd)
seconds=${SECONDS_EACH:-600}
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(manifest wav aris image_header)
export RUSTC_BOOTSTRAP=1

# Seeds, rebuilt each run from what the project renders itself.
seeds=$(mktemp -d)
trap 'rm -rf "$seeds"' EXIT
(cd "$root" && cargo run --quiet --release -- synth sonar --scene examples/sonar-prism-2views/scene.json --out "$seeds/sonar" >/dev/null)
(cd "$root" && cargo run --quiet --release -- synth room --scene examples/room-audio-ur2/scene.json --out "$seeds/room" >/dev/null)
mkdir -p corpus/manifest corpus/wav corpus/aris corpus/image_header
cp "$seeds/sonar/manifest.json" corpus/manifest/sonar.json
cp "$seeds/room/manifest.json" corpus/manifest/room.json
head -c 20000 "$seeds/room/rir.wav" > corpus/wav/rir-head.wav
cp "$seeds/sonar/frame_0.png" corpus/image_header/frame.png
aris="$root/../shared/data/aris/sample.aris"
if [ -f "$aris" ]; then
  head -c $((1024 + 2 * (1024 + 48 * 2000))) "$aris" > corpus/aris/sample-2frames.aris
else
  echo "note: $aris is absent; the aris target starts from an empty corpus"
fi
for d in regressions/*/; do
  [ -d "$d" ] && cp "$d"* "corpus/$(basename "$d")/" 2>/dev/null || true
done

summary="last-run.txt"
{
  echo "# fuzz run $(date -u +%Y-%m-%dT%H:%M:%SZ) on $(uname -m), $(nproc) cores; ${seconds} s per target"
  echo "# command: SECONDS_EACH=${seconds} tests/fuzz/run.sh ${targets[*]}"
} > "$summary"
for target in "${targets[@]}"; do
  log=$(mktemp)
  set +e
  cargo fuzz run --fuzz-dir . "$target" "corpus/$target" -- \
    -max_total_time="$seconds" -max_len=262144 -rss_limit_mb=4096 -timeout=10 -print_final_stats=1 \
    >"$log" 2>&1
  status=$?
  set -e
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo "?")
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 || true)
  crashes=$(ls "artifacts/$target" 2>/dev/null | wc -l)
  echo "$target: exit $status, $runs runs, $cov, $crashes crash files" | tee -a "$summary"
  [ $status -ne 0 ] && tail -40 "$log" | tee -a "$summary"
  rm -f "$log"
done
