cmake_minimum_required(VERSION 3.25)
project(mas_batch_sim VERSION 0.1.0 LANGUAGES CXX)

# Multi-Alpha SAC on CPU: one library target per folder, linked as DESIGN.md's graph
#   simd <- nn <- mas,  simd <- batch_env <- mas,  maps <- batch_env,  io <- nn, io <- mas

option(MAS_PORTABLE "Build for x86-64-v2 instead of -march=native" OFF)
option(MAS_WERROR "Treat warnings of the project's own targets as errors" ON)
option(MAS_BUILD_TESTS "Build the doctest suites" ON)
option(MAS_BUILD_BENCH "Build the Google Benchmark binaries" ON)
option(MAS_BUILD_FUZZ "Build the libFuzzer targets (clang; the fuzz preset)" OFF)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(Dependencies)
include(ProjectTarget)

add_subdirectory(io)
add_subdirectory(simd)
add_subdirectory(nn)
add_subdirectory(maps)
add_subdirectory(batch_env)
add_subdirectory(mas)

if(MAS_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(MAS_BUILD_BENCH)
  add_subdirectory(bench)
endif()
if(MAS_BUILD_FUZZ)
  add_subdirectory(fuzz)
endif()
