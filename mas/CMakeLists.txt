# mas: the learners and the `mas` command. For now the command has only `demo`.
add_executable(mas main.cpp)
target_link_libraries(mas PRIVATE batch_env CLI11::CLI11 fmt::fmt)
mas_target_defaults(mas)
