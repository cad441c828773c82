# libFuzzer targets (clang only): scripts/fuzz.sh builds and runs them. Not part of CI.
foreach(name pickle_fuzzer checkpoint_fuzzer safetensors_fuzzer)
  add_executable(${name} ${name}.cc)
  target_link_libraries(${name} PRIVATE scal3r::io)
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
endforeach()
