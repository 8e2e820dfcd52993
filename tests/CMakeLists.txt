find_package(GTest REQUIRED)
include(GoogleTest)

set(SKYREG_TEST_DATA ${CMAKE_CURRENT_SOURCE_DIR}/data)

function(skyreg_test name)
  cmake_parse_arguments(T "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_DEPS} GTest::gtest GTest::gtest_main skyreg_warnings)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(${name} PRIVATE SKYREG_TEST_DATA="${SKYREG_TEST_DATA}"
                                             SKYREG_BINARY="$<TARGET_FILE:skyreg>"
                                             SKYREG_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
endfunction()

skyreg_test(test_geo SOURCES geo/test_earth_model.cpp geo/test_distance.cpp geo/test_crs.cpp DEPS skyreg_geo)
skyreg_test(test_camera SOURCES camera/test_camera.cpp DEPS skyreg_camera)
skyreg_test(test_io SOURCES io/test_npy.cpp io/test_npz.cpp io/test_safetensors.cpp io/test_geotiff.cpp
                            io/test_skyreg_formats.cpp io/test_checkpoint.cpp DEPS skyreg_io)
skyreg_test(test_eval SOURCES eval/test_protocol.cpp eval/test_report.cpp eval/test_order_statistics.cpp
                              eval/test_eval_inputs.cpp DEPS skyreg_eval)
skyreg_test(test_cli SOURCES cli/test_cli.cpp cli/test_kill_restart.cpp cli/test_register_folder.cpp DEPS skyreg_eval)
add_dependencies(test_cli skyreg)
# Real-style references and drone photos made with GDAL's tools and exiv2 (gdal-bin, proj-bin).
skyreg_test(test_real_refs SOURCES cli/test_real_references.cpp DEPS skyreg_recon exiv2lib)
add_dependencies(test_real_refs skyreg)
set_source_files_properties(cli/test_real_references.cpp PROPERTIES COMPILE_OPTIONS -Wno-deprecated-declarations)

# Fresh random cases against the independent NumPy implementation of the protocol.
add_test(NAME parity_numpy_fresh_cases
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/reference/check_parity.sh $<TARGET_FILE:skyreg>)
set_tests_properties(parity_numpy_fresh_cases PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300)

skyreg_test(test_raycast SOURCES raycast/test_scene.cpp DEPS skyreg_raycast)
find_package(OpenCV REQUIRED COMPONENTS calib3d)
skyreg_test(test_synth SOURCES synth/test_synth.cpp DEPS skyreg_synth skyreg_eval opencv_calib3d)
skyreg_test(test_recon SOURCES recon/test_recon.cpp recon/test_transfer.cpp DEPS skyreg_recon skyreg_io skyreg_synth skyreg_eval)
skyreg_test(test_dataset SOURCES dataset/test_las.cpp dataset/test_laz.cpp dataset/test_surface.cpp dataset/test_builder.cpp
                                 dataset/test_build_cli.cpp DEPS skyreg_dataset skyreg_synth)
add_dependencies(test_dataset skyreg)
# The configuration against the released checkpoint's layout (torch-free).
skyreg_test(test_model_config SOURCES model/test_model_config.cpp DEPS skyreg_model_config skyreg_io)
if(SKYREG_WITH_TORCH)
  skyreg_test(test_model SOURCES model/test_mast3r.cpp model/test_model_io.cpp model/test_aliked.cpp model/test_hardtfeat.cpp DEPS skyreg_model skyreg_features)
endif()
skyreg_test(test_match SOURCES match/test_pnp_dem.cpp match/test_features.cpp match/test_knn.cpp match/test_reference_surface.cpp match/test_render_matching.cpp match/test_p3p.cpp
                               match/test_descriptor_matching.cpp DEPS skyreg_match skyreg_pipeline skyreg_synth skyreg_eval)
# What register writes: the photo drawn on a grid, the footprint.
skyreg_test(test_pipeline SOURCES pipeline/test_outputs.cpp pipeline/test_metadata_check.cpp DEPS skyreg_pipeline)
if(SKYREG_WITH_TORCH)
  skyreg_test(test_cli_model SOURCES cli/test_cli_model.cpp DEPS skyreg_io opencv_imgproc)
  add_dependencies(test_cli_model skyreg)
endif()
# README.md and docs/ agree with every command's --help (and the README stays short, linking every page).
add_test(NAME docs_agree_with_help COMMAND python3 ${CMAKE_CURRENT_SOURCE_DIR}/docs/check_docs.py $<TARGET_FILE:skyreg>
                                           ${PROJECT_SOURCE_DIR})
if(SKYREG_WITH_TORCH)
  # tools/convert_checkpoint.py on a .pth shaped like the official checkpoints (needs python3-torch).
  add_test(NAME convert_checkpoint_tool
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/reference/check_convert.sh $<TARGET_FILE:skyreg> ${PROJECT_SOURCE_DIR})
  set_tests_properties(convert_checkpoint_tool PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300)
  # scripts/gpu-check.sh's reduced build (gpu/: the network, loss and process group with no registration
  # libraries) against Debian's libtorch, and its checks on the CPU: parity with the tiny fixture and two
  # data-parallel steps with two processes over Gloo that must end with equal weights.
  add_test(NAME gpu_check_reduced_build COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/gpu-check.sh cpu)
  set_tests_properties(gpu_check_reduced_build PROPERTIES TIMEOUT 600
                       ENVIRONMENT "SKYREG_GPU_WORK=${PROJECT_BINARY_DIR}/gpu-check")
endif()
skyreg_test(test_train_data SOURCES train/test_train_data.cpp DEPS skyreg_train_data skyreg_synth)
if(SKYREG_WITH_TORCH)
  skyreg_test(test_train SOURCES train/test_loss.cpp train/test_trainer.cpp DEPS skyreg_train skyreg_synth)
  skyreg_test(test_cli_train SOURCES cli/test_cli_train.cpp DEPS skyreg_io skyreg_synth)
  add_dependencies(test_cli_train skyreg)
endif()

if(SKYREG_WITH_TORCH)
  # cmake --install into a prefix that is then moved: the installed CLI uses the prefix's plugin and
  # weights, and a program of one's own builds against find_package(skyreg) and registers a view.
  add_test(NAME install_and_consume
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install/check_install.sh ${PROJECT_BINARY_DIR}
                        ${PROJECT_BINARY_DIR}/install-check)
  set_tests_properties(install_and_consume PROPERTIES TIMEOUT 600)
endif()
