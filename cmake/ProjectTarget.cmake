# mas_target_defaults(<target>): the project's own compile settings. Dependencies stay
# untouched: their imported include directories are SYSTEM, so -Werror never sees them.
function(mas_target_defaults target)
  target_compile_features(${target} PUBLIC cxx_std_20)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wfloat-conversion)
  # a * b + c is rounded twice unless a kernel asks for xsimd::fma: the scalar references
  # and the kernels then compute the same IEEE operations, whatever the optimiser fuses.
  target_compile_options(${target} PUBLIC -ffp-contract=off)
  # GCC 12's -Wmaybe-uninitialized fires on its own AVX-512 intrinsics once Eigen or xsimd
  # inline them, and on std::vector initializer lists; its -Wrestrict on std::string's
  # operator+ (GCC PR 105329). None of it is about this project's code.
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
    target_compile_options(${target} PRIVATE -Wno-maybe-uninitialized -Wno-restrict)
  endif()

  if(MAS_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
  if(MAS_PORTABLE)
    target_compile_options(${target} PUBLIC -march=x86-64-v2)
  else()
    target_compile_options(${target} PUBLIC -march=native)
  endif()
endfunction()
