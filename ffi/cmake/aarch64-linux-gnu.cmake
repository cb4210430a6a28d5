# CMake toolchain file for aarch64 Linux with Debian's cross compilers
# (gcc-aarch64-linux-gnu g++-aarch64-linux-gnu libc6-dev-arm64-cross):
#   cmake -S examples -B build-arm64 --toolchain ffi/cmake/aarch64-linux-gnu.cmake \
#         -DCMAKE_PREFIX_PATH=/opt/mmvae-aarch64
# docs/c-api.md, "Cross-compiling for aarch64".
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)
# Headers and libraries from the target's sysroot only, never the host's; packages (mmvae's
# prefix) wherever CMAKE_PREFIX_PATH points, which is outside that sysroot.
set(CMAKE_FIND_ROOT_PATH /usr/aarch64-linux-gnu)
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE BOTH)
# try_run and the built programs run under qemu-user.
set(CMAKE_CROSSCOMPILING_EMULATOR qemu-aarch64 -L /usr/aarch64-linux-gnu)
