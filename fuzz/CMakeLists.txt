# Fuzz entry points, always built into the replay test; libFuzzer targets only with clang and
# -DSKYREG_FUZZ=ON (see `make fuzz`).
add_library(skyreg_fuzz_targets STATIC fuzz_targets.cpp)
target_link_libraries(skyreg_fuzz_targets PUBLIC skyreg_eval skyreg_dataset skyreg_model_config skyreg_train_data)
target_include_directories(skyreg_fuzz_targets PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

add_executable(fuzz_replay replay.cpp)
target_link_libraries(fuzz_replay PRIVATE skyreg_fuzz_targets)
if(SKYREG_BUILD_TESTS)
  add_test(NAME fuzz_regressions COMMAND fuzz_replay ${PROJECT_SOURCE_DIR}/tests/data/fuzz-regressions)
endif()

if(SKYREG_FUZZ)
  foreach(t npy npz safetensors pth pickle eval_json las mast3r_config json_files)
    add_executable(fuzz_${t} fuzz_${t}.cpp)
    target_link_libraries(fuzz_${t} PRIVATE skyreg_fuzz_targets -fsanitize=fuzzer)
  endforeach()
endif()
