# One Google Benchmark binary per folder; each measures its peer or roofline in the same run.
function(mas_add_bench name)
  add_executable(bench_${name} ${ARGN})
  target_link_libraries(bench_${name} PRIVATE ${name} benchmark::benchmark)
  target_include_directories(bench_${name} PRIVATE ${PROJECT_SOURCE_DIR})
  mas_target_defaults(bench_${name})
endfunction()

mas_add_bench(simd simd.cpp)
mas_add_bench(batch_env batch_env.cpp)
mas_add_bench(nn nn.cpp)
target_link_libraries(bench_nn PRIVATE nn_reference onednn OpenMP::OpenMP_CXX)
mas_add_bench(mas_core mas.cpp)
target_compile_definitions(bench_mas_core PRIVATE MAS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# The trainer benchmarks load configs/<env>/mas1.toml.
target_link_libraries(bench_mas_core PRIVATE mas_app)
