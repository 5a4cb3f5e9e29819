# batch_env: the BatchEnv contract and every environment. Knows nothing of learning.
add_library(batch_env batch_env.cpp toyhop.cpp)
target_link_libraries(batch_env PUBLIC simd)
mas_target_defaults(batch_env)
