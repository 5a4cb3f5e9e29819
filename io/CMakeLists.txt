# io: the files the project writes. One checked, atomic writer; checked appends; the advisory
# lock that gives a run directory one owner. Knows nothing of networks or environments.
add_library(io files.cpp)
target_include_directories(io PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(io PUBLIC fmt::fmt)
mas_target_defaults(io)
