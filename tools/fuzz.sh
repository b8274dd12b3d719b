#!/usr/bin/env bash
# Fuzz the loaders with cargo-fuzz (libFuzzer) on the nightly toolchain.
#
#   tools/fuzz.sh [SECONDS] [TARGET...]     default: 600 s each, every target
#
# Targets (fuzz/fuzz_targets/, bodies in src/fuzzing.rs): tensor_io,
# checkpoint, dataset, mano_asset, kernel_attrs. Runs them one at a time
# with one job and one worker (-jobs=1 -workers=1), from the seeds of
# tools/fuzz_seeds.py plus real files made by the release binary. A crash
# leaves its input in fuzz/artifacts/<target>/; copy it to
# fuzz/regressions/<target>/ so `cargo test --test fuzz_regressions` keeps
# it. Each run's last libFuzzer lines (execs, cov:) go to
# fuzz/logs/<target>.log. Needs `cargo install cargo-fuzz` and
# `rustup toolchain install nightly`.
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-600}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(tensor_io checkpoint dataset mano_asset kernel_attrs)

export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-$(mktemp -d)}
python3 tools/fuzz_seeds.py fuzz/corpus
# Real inputs from the binary (small sizes).
bin=${LATENTACT_BIN:-target/release/latentact}
[ -x "$bin" ] || cargo build --release
work=$(mktemp -d)
"$bin" mano export --out "$work/mano.safetensors" >/dev/null 2>&1
cp "$work/mano.safetensors" fuzz/corpus/mano_asset/seed-procedural 2>/dev/null || {
  mkdir -p fuzz/corpus/mano_asset; cp "$work/mano.safetensors" fuzz/corpus/mano_asset/seed-procedural; }
"$bin" data synth --clips 2 --frames 2 --shard-size 2 --out "$work/ds" >/dev/null 2>&1
mkdir -p fuzz/corpus/dataset
python3 - "$work/ds" fuzz/corpus/dataset/seed-synth <<'PY'
import json, struct, sys, os
ds, out = sys.argv[1], sys.argv[2]
m = open(os.path.join(ds, "manifest.json"), "rb").read()
shard = json.loads(m)["shards"][0]["file"]
s = open(os.path.join(ds, shard), "rb").read()
open(out, "wb").write(struct.pack("<I", len(m)) + m + s)
PY
cp "$work/ds/"*.safetensors fuzz/corpus/tensor_io/seed-shard
rm -rf "$work"
# Everything in the regression corpus is a seed too.
for t in "${targets[@]}"; do
  mkdir -p "fuzz/corpus/$t"
  [ -d "fuzz/regressions/$t" ] && cp -n fuzz/regressions/"$t"/* "fuzz/corpus/$t/" 2>/dev/null || true
done

cargo +nightly fuzz build -O -a -s none
mkdir -p fuzz/logs
for t in "${targets[@]}"; do
  echo "== $t: ${secs} s"
  rm -f fuzz-0.log
  # With -jobs=1 libFuzzer runs one child whose output goes to fuzz-0.log.
  cargo +nightly fuzz run -O -a -s none "$t" "fuzz/corpus/$t" -- \
    -max_total_time="$secs" -jobs=1 -workers=1 -max_len=4194304 -rss_limit_mb=4096 \
    -timeout=30 -print_final_stats=1 >"fuzz/logs/$t.run.log" 2>&1 || true
  [ -f fuzz-0.log ] && mv fuzz-0.log "fuzz/logs/$t.log"
  grep -E "^#[0-9]+.*DONE|^stat::number_of_executed_units|^stat::peak_rss|ERROR|panicked|deadly" \
    "fuzz/logs/$t.log" "fuzz/logs/$t.run.log" 2>/dev/null || true
done
