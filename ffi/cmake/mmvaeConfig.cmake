# find_package(mmvae) -> imported targets mmvae::mmvae (shared) and mmvae::mmvae_static.
get_filename_component(_mmvae_prefix "${CMAKE_CURRENT_LIST_DIR}/../../.." ABSOLUTE)

if(NOT TARGET mmvae::mmvae)
  add_library(mmvae::mmvae SHARED IMPORTED)
  set_target_properties(mmvae::mmvae PROPERTIES
    IMPORTED_LOCATION "${_mmvae_prefix}/lib/libmmvae.so"
    INTERFACE_INCLUDE_DIRECTORIES "${_mmvae_prefix}/include")
  add_library(mmvae::mmvae_static STATIC IMPORTED)
  set_target_properties(mmvae::mmvae_static PROPERTIES
    IMPORTED_LOCATION "${_mmvae_prefix}/lib/libmmvae.a"
    INTERFACE_INCLUDE_DIRECTORIES "${_mmvae_prefix}/include"
    INTERFACE_LINK_LIBRARIES "pthread;dl;m")
endif()
unset(_mmvae_prefix)
