#!/usr/bin/env bash
# Fails if the core library (built with --no-default-features) has a direct
# dependency outside the design card: wgpu, bytemuck, pollster, glam,
# safetensors, half. Normal dependencies only (dev-dependencies such as naga
# are for the tests), on every target platform.
set -euo pipefail
cd "$(dirname "$0")/.."

card=(wgpu bytemuck pollster glam safetensors half)

# `cargo tree` has no --lib; the package's normal dependencies are the
# library's (the binary adds none of its own).
tree=$(cargo tree -p latentact --no-default-features -e normal --target all \
  --depth 1 --prefix depth --format '{p}')
echo "$tree"
direct=$(sed -n 's/^1//p' <<<"$tree" | awk '{print $1}' | sort -u)
if [ -z "$direct" ]; then
  echo "check-core-deps: cargo tree listed no dependencies" >&2
  exit 1
fi

bad=()
for dep in $direct; do
  ok=0
  for allowed in "${card[@]}"; do
    [ "$dep" = "$allowed" ] && ok=1
  done
  [ "$ok" = 1 ] || bad+=("$dep")
done
if [ "${#bad[@]}" -gt 0 ]; then
  echo "check-core-deps: the core depends on crates outside the design card: ${bad[*]}" >&2
  echo "(allowed: ${card[*]}; gate the code that needs them behind the models or cli feature)" >&2
  exit 1
fi
echo "check-core-deps: ok (direct dependencies: $(echo $direct))"
