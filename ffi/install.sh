#!/usr/bin/env bash
# Build libmmvae (release by default) and install it into PREFIX:
#   PREFIX/include/mmvae.h, PREFIX/lib/libmmvae.{so,a}, PREFIX/lib/pkgconfig/mmvae.pc,
#   PREFIX/lib/cmake/mmvae/ (find_package(mmvae) -> target mmvae::mmvae).
# Usage: ffi/install.sh PREFIX
#   MMVAE_PROFILE=dev installs the dev-profile build instead.
#   MMVAE_TARGET=TRIPLE (e.g. aarch64-unknown-linux-gnu) cross-builds for that target; cargo
#   needs its linker (CARGO_TARGET_<TRIPLE>_LINKER). docs/c-api.md, "Cross-compiling for aarch64".
set -euo pipefail
prefix=${1:?usage: ffi/install.sh PREFIX}
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
profile=${MMVAE_PROFILE:-release}
target_triple=${MMVAE_TARGET:-}
dir=$profile
[ "$profile" = dev ] && dir=debug
if [ -n "$target_triple" ]; then
  cargo build --profile "$profile" -p mmvae-ffi --target "$target_triple"
  target=${CARGO_TARGET_DIR:-$root/target}/$target_triple/$dir
  processor=${target_triple%%-*}
else
  cargo build --profile "$profile" -p mmvae-ffi
  target=${CARGO_TARGET_DIR:-$root/target}/$dir
  processor=$(uname -m)
fi
version=$(sed -n 's/^#define MMVAE_VERSION "\(.*\)"/\1/p' include/mmvae.h)

mkdir -p "$prefix/include" "$prefix/lib/pkgconfig" "$prefix/lib/cmake/mmvae"
prefix=$(cd "$prefix" && pwd)
install -m 644 include/mmvae.h "$prefix/include/"
install -m 755 "$target/libmmvae.so" "$prefix/lib/"
install -m 644 "$target/libmmvae.a" "$prefix/lib/"
sed -e "s|@PREFIX@|$prefix|g" -e "s|@VERSION@|$version|g" ffi/cmake/mmvae.pc.in > "$prefix/lib/pkgconfig/mmvae.pc"
install -m 644 ffi/cmake/mmvaeConfig.cmake "$prefix/lib/cmake/mmvae/"
sed -e "s|@VERSION@|$version|g" -e "s|@PROCESSOR@|$processor|g" ffi/cmake/mmvaeConfigVersion.cmake.in \
  > "$prefix/lib/cmake/mmvae/mmvaeConfigVersion.cmake"
echo "installed libmmvae $version ($processor) into $prefix"
