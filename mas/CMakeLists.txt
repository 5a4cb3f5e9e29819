# mas: alpha distributions, replay buffer, the SACV0 / SACV1 / MAS learner, the trainer and
# its evaluation passes. The only folder that knows both the networks and the environments;
# it knows nothing of files, command lines or sweeps (app/ does).
add_library(mas_core alpha_dist.cpp alpha_value.cpp replay.cpp sac_config.cpp policy.cpp sac.cpp
                     evaluation.cpp trainer.cpp)
target_link_libraries(mas_core PUBLIC nn batch_env fmt::fmt)
mas_target_defaults(mas_core)
