# simd: lanes = agents. Aligned SoA storage, vector math, the counter-based RNG, samplers.
add_library(simd random.cpp memory.cpp)
target_include_directories(simd PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(simd PUBLIC xsimd TBB::tbb)
mas_target_defaults(simd)
