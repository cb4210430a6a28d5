#!/usr/bin/env bash
# CI for aarch64 Linux, cross-built on x86-64 and run under qemu-user: the kernels', the
# runtime's and the ffi crate's tests (C programs included), then libmmvae (.so and .a)
# installed into a cross prefix, the examples built against it with CMake and the toolchain
# file ffi/cmake/aarch64-linux-gnu.cmake, and control_loop's trajectory on a shipped model
# compared bit for bit with the x86-64 build's (the runtime gives the same bits on every CPU).
# Runs on a clean machine with the Rust toolchain, gcc and Python; installs the rest (as root).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never
export CARGO_INCREMENTAL=0

t0=$(date +%s)
stamp() { echo "cross-aarch64: $1 after $(( $(date +%s) - t0 )) s"; }
die() { echo "cross-aarch64: $*" >&2; exit 1; }

triple=aarch64-unknown-linux-gnu
sysroot=/usr/aarch64-linux-gnu
packages=(gcc-aarch64-linux-gnu g++-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user)
have_tools() {
  command -v aarch64-linux-gnu-gcc && command -v aarch64-linux-gnu-g++ &&
    command -v qemu-aarch64 && [ -f "$sysroot/include/stdio.h" ]
}
if ! have_tools >/dev/null; then
  [ "$(id -u)" = 0 ] || die "missing cross tools and not root: apt-get install ${packages[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get install -y -qq --no-install-recommends "${packages[@]}" >/dev/null ||
    { apt-get update -qq && apt-get install -y -qq --no-install-recommends "${packages[@]}" >/dev/null; } ||
    die "apt-get could not install ${packages[*]}"
  have_tools >/dev/null || die "installed ${packages[*]}, but the cross tools are still missing"
fi
rustup target add "$triple" >/dev/null 2>&1 || die "rustup target add $triple failed"
command -v cmake >/dev/null || python3 -m pip install --quiet cmake
stamp "tools"

runner="qemu-aarch64 -L $sysroot"
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER=$runner
# The compilers ffi/tests/c_programs.rs builds the C and C++ test programs with.
export CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc
export CXX_aarch64_unknown_linux_gnu=aarch64-linux-gnu-g++

# Every instruction set of the emulated CPU (NEON) against scalar and the f64 references; the C
# programs against the aarch64 libmmvae (ASan/UBSan, bit-exact control loop, scene replay,
# C++ wrapper, static library, 1 kHz follower, no allocation, no system call under -strace).
cargo test -p mmvae-kernels -p mmvae-runtime -p mmvae-ffi --target "$triple"
stamp "tests under qemu"

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# The dev-profile libraries the tests just built: a release build would add minutes, not coverage.
MMVAE_PROFILE=dev MMVAE_TARGET=$triple bash ffi/install.sh "$work/arm64"
aarch64-linux-gnu-readelf -h "$work/arm64/lib/libmmvae.so" | grep -q 'Machine: *AArch64' ||
  die "the installed libmmvae.so is not an aarch64 library"
cmake -S examples -B "$work/arm64/build" --toolchain "$PWD/ffi/cmake/aarch64-linux-gnu.cmake" \
  -DCMAKE_PREFIX_PATH="$work/arm64" >/dev/null
cmake --build "$work/arm64/build" >/dev/null
# The same examples for x86-64, the reference for the comparison below.
MMVAE_PROFILE=dev bash ffi/install.sh "$work/x86-64"
cmake -S examples -B "$work/x86-64/build" -DCMAKE_PREFIX_PATH="$work/x86-64" >/dev/null
cmake --build "$work/x86-64/build" --target control_loop >/dev/null
stamp "install + CMake package (aarch64 and x86-64)"

# One trajectory and its caption, without the timings: bits of every value, then the words.
model=models/tabletop.safetensors
python3 -c 'import sys; sys.stdout.buffer.write(bytes(i * 37 % 251 for i in range(64 * 64 * 3)))' \
  >"$work/image.rgb"
trajectory() {
  "$@" "$model" "$work/image.rgb" "move left the soap" --fast --bits |
    sed -e '/^libmmvae /d' -e '/^load /d' -e 's/^generate [0-9.]* us, /generate: /' \
      -e 's/^caption [0-9.]* us:/caption:/'
}
trajectory "$work/x86-64/build/control_loop" >"$work/x86-64.out" || die "x86-64 control_loop failed"
trajectory $runner "$work/arm64/build/control_loop" >"$work/arm64.out" ||
  die "aarch64 control_loop failed"
trajectory $runner "$work/arm64/build/control_loop_static" >"$work/arm64-static.out" ||
  die "aarch64 control_loop_static failed"
steps=$(sed -n 's/^generate: \([0-9]*\) steps$/\1/p' "$work/x86-64.out")
[ "${steps:-0}" -gt 0 ] || die "control_loop generated no trajectory: $(cat "$work/x86-64.out")"
[ "$(grep -c '^[0-9a-f]\{8\}\( [0-9a-f]\{8\}\)\{3\}$' "$work/x86-64.out")" = "$steps" ] ||
  die "control_loop printed other than $steps steps of 4 values: $(cat "$work/x86-64.out")"
# An exponent of all ones is an infinity or a NaN.
if grep -E '^[0-9a-f ]{35}$' "$work/x86-64.out" | grep -E '(^| )(7f[89a-f]|ff[89a-f])'; then
  die "control_loop's trajectory is not finite"
fi
grep -q '^caption: .' "$work/x86-64.out" || die "control_loop gave no caption"
diff -u "$work/x86-64.out" "$work/arm64.out" || die "aarch64 control_loop differs from x86-64's"
diff -u "$work/x86-64.out" "$work/arm64-static.out" ||
  die "aarch64 control_loop_static differs from x86-64's"
echo "cross-aarch64: control_loop: $steps steps and caption, aarch64 (shared, static) = x86-64, bit for bit"
stamp "control_loop aarch64 = x86-64"
