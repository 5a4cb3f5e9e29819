# nn: alpha-conditioned MLPs with fused kernels, Adam, the squashed-Gaussian head, twin Q.
# Knows nothing of environments.
add_library(nn kernels.cpp optimizer_passes.cpp bf16.cpp bf16_transpose.cpp bf16_thin.cpp bf16_thin_delta.cpp bf16_narrow.cpp mlp.cpp gaussian.cpp adam.cpp serialize.cpp)
target_link_libraries(nn PUBLIC simd io)
mas_target_defaults(nn)

# The Eigen reference (nn/reference.hpp): for tests and benchmarks only.
add_library(nn_reference INTERFACE)
target_link_libraries(nn_reference INTERFACE nn Eigen3::Eigen)
