# One doctest executable per folder; ctest runs each on every TBB thread count of
# MAS_TEST_THREADS (1 and 2; the sanitizer preset runs 2 only, since the suites themselves
# compare 1 against 2 threads where results must agree, and release runs both).
set(MAS_TEST_THREADS "1;2" CACHE STRING "TBB thread counts ctest runs each doctest suite on")
# In the sanitizer and portable builds the test files (their assertions, the Eigen references
# they hold, the header code they instantiate, and app/sweep_team_solo.cpp, which mas_app_tests
# compiles in) are compiled at -O1, the libraries' own files at the preset's level; Release, the
# build that ships, compiles everything alike. Measured on the AMD Zen 5 kind, the test files'
# CPU seconds: sanitizer 216 against 295 at -O2, portable 102 against 130 at -O3, the suites as
# fast (147 s and 31 s on 2 cores).
if(CMAKE_CXX_FLAGS MATCHES "sanitize" OR MAS_PORTABLE)
  add_compile_options(-O1)
endif()
add_library(test_main OBJECT support/test_main.cpp)
target_link_libraries(test_main PUBLIC doctest::doctest TBB::tbb)
mas_target_defaults(test_main)

function(mas_add_test_suite name)
  add_executable(${name}_tests ${ARGN})
  target_link_libraries(${name}_tests PRIVATE test_main ${name})
  target_include_directories(${name}_tests PRIVATE ${PROJECT_SOURCE_DIR})
  mas_target_defaults(${name}_tests)
  foreach(threads IN LISTS MAS_TEST_THREADS)
    add_test(NAME ${name}_${threads}t COMMAND ${name}_tests)
    set_tests_properties(${name}_${threads}t PROPERTIES ENVIRONMENT "MAS_THREADS=${threads}")
  endforeach()
endfunction()

mas_add_test_suite(io io/files_test.cpp)
mas_add_test_suite(simd simd/layout_test.cpp simd/vmath_test.cpp simd/philox_test.cpp
                   simd/random_test.cpp simd/parallel_test.cpp)
target_link_libraries(simd_tests PRIVATE random123)
mas_add_test_suite(nn nn/kernels_test.cpp nn/bf16_test.cpp nn/mlp_bf16_test.cpp nn/mlp_test.cpp nn/gaussian_test.cpp
                   nn/serialize_test.cpp nn/alpha_test.cpp)
target_link_libraries(nn_tests PRIVATE nn_reference)
mas_add_test_suite(batch_env batch_env/batch_env_test.cpp batch_env/toyhop_test.cpp
                   batch_env/mujoco_test.cpp batch_env/car_test.cpp batch_env/car_expert_test.cpp
                   batch_env/traffic_test.cpp)
mas_add_test_suite(mas_core mas/alpha_dist_test.cpp mas/replay_test.cpp mas/sac_test.cpp
                   mas/trainer_test.cpp)
target_compile_definitions(mas_core_tests PRIVATE MAS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# The trainer's tests write their small runs as the application does (parse_config, run
# directories); the learner itself does not link the application.
target_link_libraries(mas_core_tests PRIVATE nn_reference mas_app)
mas_add_test_suite(mas_app app/config_test.cpp app/commands_test.cpp app/cli_test.cpp
                   ${PROJECT_SOURCE_DIR}/app/sweep_team_solo.cpp)
target_link_libraries(mas_app_tests PRIVATE mas_cli)
target_compile_definitions(mas_app_tests PRIVATE MAS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
mas_add_test_suite(maps maps/road_map_test.cpp maps/lane_graph_test.cpp maps/road_geometry_test.cpp
                   maps/curb_scene_test.cpp maps/box_scene_test.cpp)
add_test(NAME maps_data_regenerates COMMAND python3 ${PROJECT_SOURCE_DIR}/scripts/make_maps.py --check)

# The mas command under SIGINT, SIGKILL and its own errors: real runs of a few seconds. Not in
# the sanitizer build, where a run takes ~50x longer (the in-process tests of
# app/commands_test.cpp take the same paths there), nor in the portable one: these runs test
# the command's files and processes, which do not depend on the register width.
if(NOT CMAKE_CXX_FLAGS MATCHES "sanitize" AND NOT MAS_PORTABLE)
  add_test(NAME mas_crash_consistency COMMAND ${PROJECT_SOURCE_DIR}/tests/cli/crash_test.sh $<TARGET_FILE:mas> 5)
  # `mpirun mas sweep`: 2 ranks against the serial sweep, and a rank killed mid-sweep. As root,
  # OpenMPI wants both variables.
  if(MAS_MPI)
    add_test(NAME mas_mpi_sweep
             COMMAND ${PROJECT_SOURCE_DIR}/tests/cli/mpi_sweep_test.sh $<TARGET_FILE:mas> ${MPIEXEC_EXECUTABLE})
    set_tests_properties(mas_mpi_sweep PROPERTIES ENVIRONMENT
      "OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1")
  endif()
endif()

# The masbatch module under pytest, with env_trace (the C++ environment stepped directly) to
# compare against. Not in the sanitizer builds: python3 cannot load a sanitized module
# without preloading the runtime.
if(MAS_PYTHON_MODULE)
  add_executable(env_trace python/env_trace.cpp)
  target_link_libraries(env_trace PRIVATE batch_env)
  target_include_directories(env_trace PRIVATE ${PROJECT_SOURCE_DIR})
  mas_target_defaults(env_trace)
  add_test(NAME python_masbatch
           COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/python)
  set_tests_properties(python_masbatch PROPERTIES ENVIRONMENT
    "PYTHONPATH=${PROJECT_BINARY_DIR}/python;MAS_ENV_TRACE=$<TARGET_FILE:env_trace>;MAS_SOURCE_DIR=${PROJECT_SOURCE_DIR};MAS_BUILD_DIR=${PROJECT_BINARY_DIR};MAS_THREADS=2")
endif()

# The results pages (scripts/check_results): every table remade from the runs committed beside
# it, and every page's sample run retrained with this build; and the pytest suite of the
# scripts behind them. Only in the -march=native Release build, the kind that made the pages'
# runs (another build orders its float sums differently).
if(CMAKE_BUILD_TYPE STREQUAL "Release" AND NOT MAS_PORTABLE AND NOT CMAKE_CXX_FLAGS MATCHES "sanitize")
  add_test(NAME results_pages
           COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/scripts/check_results --mas $<TARGET_FILE:mas>)
  add_test(NAME scripts_pytest
           COMMAND /usr/bin/python3 -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/scripts)
endif()

# ctest -j starts the tests of highest COST first. Without these, a clean build's ctest (which
# has no timings of its own yet) started the results pages' 75 s last, and ran it alone on one
# core at the end. The costs are ranks from the seconds each test took in a clean clone's
# scripts/test (AMD Zen 5, 2 vCPU): the suites by their times in the sanitizer build (batch_env
# 90, mas_core 90, mas_app 60), and the tests that the sanitizer build does not run above every
# suite, longest first, since the other builds run the suites in 3-12 s.
function(mas_test_cost test cost)
  if(TEST ${test})
    set_tests_properties(${test} PROPERTIES COST ${cost})
  endif()
endfunction()
mas_test_cost(results_pages 200)
mas_test_cost(python_masbatch 150)
mas_test_cost(mas_mpi_sweep 120)
mas_test_cost(mas_crash_consistency 110)
foreach(threads IN LISTS MAS_TEST_THREADS)
  mas_test_cost(batch_env_${threads}t 90)
  mas_test_cost(mas_core_${threads}t 90)
  mas_test_cost(mas_app_${threads}t 60)
  mas_test_cost(nn_${threads}t 19)
endforeach()
