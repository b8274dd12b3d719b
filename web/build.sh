#!/usr/bin/env bash
# Builds what web/www serves:
#   www/pkg     the wasm module and its JS glue (wasm-bindgen --target web);
#   www/assets  a tiny synthetic world's clips, a tiny LatentAct trained on it,
#               kernel cases, and the native outputs the pages compare with
#               (examples/web_assets.rs).
# Then `python3 -m http.server -d web/www` serves the pages, or
# `python3 web/browser_test.py` tests them in headless Chromium.
#
# Needs the wasm32-unknown-unknown target and wasm-bindgen-cli of the exact
# version web/Cargo.toml pins (both are installed here when missing).
set -euo pipefail
cd "$(dirname "$0")/.."
WASM_BINDGEN_VERSION=0.2.130

rustup target list --installed | grep -qx wasm32-unknown-unknown \
  || rustup target add wasm32-unknown-unknown
if [ "$(wasm-bindgen --version 2>/dev/null | awk '{print $2}')" != "$WASM_BINDGEN_VERSION" ]; then
  cargo install wasm-bindgen-cli --version "=$WASM_BINDGEN_VERSION"
fi

echo "build.sh: the wasm module" >&2
cargo build --release --manifest-path web/Cargo.toml --target wasm32-unknown-unknown \
  --target-dir web/target
rm -rf web/www/pkg
wasm-bindgen --target web --no-typescript --out-dir web/www/pkg \
  web/target/wasm32-unknown-unknown/release/latentact_web.wasm

echo "build.sh: a tiny world, a tiny LatentAct and the native outputs" >&2
cargo build --release --bin latentact --example web_assets
bin="${CARGO_TARGET_DIR:-target}/release"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$bin/latentact" data synth --clips 96 --frames 8 --seed 1 --out "$work/world" >/dev/null
"$bin/latentact" train intercode --data "$work/world" --preset tiny --steps 60 --epochs 1000 \
  --out "$work/run/intercode" >/dev/null
for stage in indexer interpred; do
  "$bin/latentact" train "$stage" --data "$work/world" --preset tiny --steps 60 --epochs 1000 \
    --intercode "$work/run/intercode/best.safetensors" --out "$work/run/$stage" >/dev/null
done
rm -rf web/www/assets
"$bin/examples/web_assets" "$work/world" "$work/run" web/www/assets 2 tiny
echo "build.sh: done; serve web/www" >&2
