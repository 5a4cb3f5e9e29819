# libFuzzer targets, built by the fuzz preset (clang, ASan + UBSan, -fsanitize=fuzzer) and run
# by scripts/fuzz. Each exercises one loader of untrusted input: it must accept the input or
# refuse it with the loader's documented exception, and never crash, leak or hang.
foreach(name config checkpoint mjcf road_map)
  add_executable(fuzz_${name} ${name}_fuzz.cpp)
  target_link_libraries(fuzz_${name} PRIVATE mas_app)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  mas_target_defaults(fuzz_${name})
endforeach()
