#!/usr/bin/env bash
# A newer lavapipe beside the system's, for measuring only: unpacks Mesa's
# Vulkan drivers from Debian 13's backports (26.1 at the time of writing) with
# every library they need, Debian 13's glibc included, into a private folder.
# Nothing is installed system-wide. Commands run under it through that glibc's
# loader, so a binary built on Debian 12 runs unchanged:
#
#   tools/newer-mesa.sh install            # once: ~60 MB of packages
#   tools/newer-mesa.sh run latentact info # "driver: llvmpipe Mesa 26.1..."
#   tools/newer-mesa.sh run latentact bench --filter model/
#
# SUITE (default trixie-backports) and DIR (default
# ~/.cache/latentact-mesa-next) can be set in the environment. The mirror is
# the one the machine's own Debian source stanza names; none is written here.
# docs/performance.md ("Session 20") has what the newer driver changes.
set -euo pipefail

SUITE="${SUITE:-trixie-backports}"
BASE_SUITE="${SUITE%-backports}"
DIR="${DIR:-$HOME/.cache/latentact-mesa-next}"
ROOT="$DIR/root"
LIBS="$ROOT/usr/lib/x86_64-linux-gnu"

mirror() {
  local uri=""
  if [ -r /etc/apt/sources.list.d/debian.sources ]; then
    uri=$(awk '/^URIs:/ {print $2; exit}' /etc/apt/sources.list.d/debian.sources)
  fi
  if [ -z "$uri" ] && [ -r /etc/apt/sources.list ]; then
    uri=$(awk '$1 == "deb" && $0 !~ /security/ {for (i = 2; i <= NF; i++) if ($i ~ /^[a-z]+:\/\//) {print $i; exit}}' /etc/apt/sources.list)
  fi
  if [ -z "$uri" ]; then
    echo "newer-mesa: no Debian mirror found in /etc/apt/sources.list.d/debian.sources or /etc/apt/sources.list" >&2
    exit 1
  fi
  echo "${uri%/}"
}

install() {
  local m
  m=$(mirror)
  mkdir -p "$DIR/debs" "$ROOT"
  for s in "$BASE_SUITE" "$SUITE"; do
    echo "newer-mesa: package index of $s"
    curl -fsS -m 300 "$m/dists/$s/main/binary-amd64/Packages.xz" | xz -dc > "$DIR/Packages-$s"
  done
  # Resolve mesa-vulkan-drivers' dependencies: the backports version of a
  # package where it has one (Mesa, libdrm, LLVM), else the base suite's.
  python3 - "$DIR/Packages-$BASE_SUITE" "$DIR/Packages-$SUITE" > "$DIR/packages.txt" <<'EOF'
import re, sys

def parse(path):
    packages = {}
    for block in open(path).read().split("\n\n"):
        fields = dict(re.findall(r"^([A-Za-z-]+): (.*)$", block, re.M))
        if "Package" in fields:
            packages.setdefault(fields["Package"], fields)
    return packages

base, backports = parse(sys.argv[1]), parse(sys.argv[2])
provides = {}
for index in (base, backports):
    for name, fields in index.items():
        for p in fields.get("Provides", "").split(","):
            if p.strip():
                provides.setdefault(p.split()[0], name)
wanted, chosen = ["mesa-vulkan-drivers", "libvulkan1"], {}
while wanted:
    name = wanted.pop()
    if name in chosen:
        continue
    fields = backports.get(name) or base.get(name)
    if fields is None:
        if name in provides:
            wanted.append(provides[name])
            continue
        sys.exit(f"newer-mesa: no package {name} in the index")
    chosen[name] = fields
    for dep in (fields.get("Depends", "") + "," + fields.get("Pre-Depends", "")).split(","):
        if dep.strip():
            wanted.append(dep.split("|")[0].split()[0].split(":")[0])
for name, fields in sorted(chosen.items()):
    print(name, fields["Version"], fields["Filename"])
EOF
  while read -r name version file; do
    deb="$DIR/debs/$(basename "$file")"
    if [ ! -s "$deb" ]; then
      curl -fsS -m 300 -o "$deb.part" "$m/$file"
      mv "$deb.part" "$deb"
    fi
    dpkg-deb -x "$deb" "$ROOT"
  done < "$DIR/packages.txt"
  local version
  version=$(awk '$1 == "mesa-vulkan-drivers" {print $2}' "$DIR/packages.txt")
  cat > "$DIR/lvp_icd.json.part" <<EOF
{"file_format_version": "1.0.1", "ICD": {"library_path": "$LIBS/libvulkan_lvp.so", "api_version": "1.4.0"}}
EOF
  mv "$DIR/lvp_icd.json.part" "$DIR/lvp_icd.json"
  echo "newer-mesa: Mesa $version from $SUITE in $DIR ($(wc -l < "$DIR/packages.txt") packages)"
}

run() {
  if [ ! -r "$DIR/lvp_icd.json" ]; then
    echo "newer-mesa: not installed in $DIR; run '$0 install' first" >&2
    exit 1
  fi
  local cmd="$1"
  shift
  # The loader needs a path: resolve bare command names through PATH.
  if [[ "$cmd" != */* ]]; then cmd=$(command -v "$cmd"); fi
  VK_DRIVER_FILES="$DIR/lvp_icd.json" VK_ICD_FILENAMES="$DIR/lvp_icd.json" \
    exec "$LIBS/ld-linux-x86-64.so.2" --library-path "$LIBS" "$cmd" "$@"
}

case "${1:-}" in
  install) install ;;
  run) shift; [ $# -gt 0 ] || { echo "usage: $0 run COMMAND [ARGS...]" >&2; exit 2; }; run "$@" ;;
  *) sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; exit 2 ;;
esac
