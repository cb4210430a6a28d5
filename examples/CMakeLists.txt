# Builds the C and C++ examples against an installed libmmvae:
#   ffi/install.sh /tmp/mmvae && cmake -S examples -B build/examples -DCMAKE_PREFIX_PATH=/tmp/mmvae
#   cmake --build build/examples
cmake_minimum_required(VERSION 3.16)
project(mmvae_examples C CXX)
set(CMAKE_C_STANDARD 11)
set(CMAKE_CXX_STANDARD 17)
find_package(mmvae 0.2 REQUIRED)
find_package(Threads REQUIRED)

add_executable(control_loop c/control_loop.c)
target_compile_options(control_loop PRIVATE -Wall -Wextra -Werror -pedantic)
target_link_libraries(control_loop PRIVATE mmvae::mmvae)

add_executable(generate_cpp cpp/generate.cpp)
target_compile_options(generate_cpp PRIVATE -Wall -Wextra -Werror -pedantic)
target_link_libraries(generate_cpp PRIVATE mmvae::mmvae)

# Plan in one thread, follow at 1 kHz in another (docs/c-api.md, "Real-time use").
add_executable(realtime_follow cpp/realtime_follow.cpp)
target_compile_options(realtime_follow PRIVATE -Wall -Wextra -Werror -pedantic)
target_link_libraries(realtime_follow PRIVATE mmvae::mmvae Threads::Threads)

add_executable(control_loop_static c/control_loop.c)
target_compile_options(control_loop_static PRIVATE -Wall -Wextra -Werror -pedantic)
target_link_libraries(control_loop_static PRIVATE mmvae::mmvae_static)
