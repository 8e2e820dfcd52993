cmake_minimum_required(VERSION 3.18)
project(skyreg VERSION 0.1.0 LANGUAGES CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

option(SKYREG_BUILD_TESTS "Build the GoogleTest suite" ON)
option(SKYREG_BUILD_BENCH "Build the Google Benchmark programs" ON)
option(SKYREG_FUZZ "Build libFuzzer targets (clang; everything instrumented with ASan + UBSan)" OFF)
if(SKYREG_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined -g -O1)
  add_link_options(-fsanitize=address,undefined)
endif()

include(GNUInstallDirs)

find_package(Threads REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenCV REQUIRED COMPONENTS core imgproc features2d calib3d)
find_package(GDAL CONFIG REQUIRED)
find_package(PROJ CONFIG REQUIRED)
# Debian's libzip CMake config insists on the zipcmp/zipmerge tools; pkg-config needs only the library.
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBZIP REQUIRED IMPORTED_TARGET libzip)
pkg_check_modules(LIBDEFLATE REQUIRED IMPORTED_TARGET libdeflate)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(exiv2 CONFIG REQUIRED)  # drone photos' EXIF/XMP
list(APPEND CMAKE_MODULE_PATH /usr/share/cmake/geographiclib)
find_package(GeographicLib REQUIRED)

add_library(skyreg_warnings INTERFACE)
target_compile_options(skyreg_warnings INTERFACE -Wall -Wextra -Wpedantic)

# One library target per module (DESIGN.md). Dependencies point downwards only:
# core <- geo <- camera <- io <- eval <- apps; core <- raycast; io + raycast <- synth.
function(skyreg_module name)
  cmake_parse_arguments(M "" "" "SOURCES;DEPS" ${ARGN})
  add_library(skyreg_${name} ${M_SOURCES})
  target_include_directories(skyreg_${name} PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
                                                   $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
  target_link_libraries(skyreg_${name} PUBLIC ${M_DEPS} PRIVATE $<BUILD_INTERFACE:skyreg_warnings>)
  target_compile_features(skyreg_${name} PUBLIC cxx_std_17)
  set_target_properties(skyreg_${name} PROPERTIES EXPORT_NAME ${name})  # skyreg::<name> when installed
endfunction()

skyreg_module(core SOURCES src/core/error.cpp src/core/fs.cpp src/core/progress.cpp src/core/memory.cpp
              DEPS Threads::Threads)
skyreg_module(geo SOURCES src/geo/earth_model.cpp src/geo/distance.cpp src/geo/enu.cpp src/geo/crs.cpp
              DEPS skyreg_core Eigen3::Eigen PROJ::proj)
target_include_directories(skyreg_geo PRIVATE ${GeographicLib_INCLUDE_DIRS})
target_link_libraries(skyreg_geo PRIVATE $<BUILD_INTERFACE:${GeographicLib_LIBRARIES}> $<INSTALL_INTERFACE:GeographicLib>)
skyreg_module(camera SOURCES src/camera/rotation.cpp src/camera/pinhole.cpp
              DEPS skyreg_geo Eigen3::Eigen)
skyreg_module(io SOURCES src/io/ndarray.cpp src/io/npy.cpp src/io/npz.cpp src/io/safetensors.cpp
                         src/io/pickle.cpp src/io/checkpoint.cpp src/io/torch_checkpoint.cpp src/io/zip_util.cpp
                         src/io/image.cpp src/io/geotiff.cpp src/io/json.cpp src/io/skyreg_formats.cpp
                         src/io/skyreg_folder.cpp src/io/gdal_api.cpp src/io/drone_metadata.cpp src/io/polygons.cpp
              DEPS skyreg_camera nlohmann_json::nlohmann_json opencv_core opencv_imgproc)
# GDAL is opened with dlopen on first use (src/io/gdal_api.hpp): headers only at build time.
target_include_directories(skyreg_io PRIVATE $<TARGET_PROPERTY:GDAL::GDAL,INTERFACE_INCLUDE_DIRECTORIES>)
target_compile_definitions(skyreg_io PRIVATE SKYREG_GDAL_LIBRARY="$<TARGET_FILE:GDAL::GDAL>")
target_link_libraries(skyreg_io PRIVATE PkgConfig::LIBZIP PkgConfig::LIBDEFLATE ${CMAKE_DL_LIBS} exiv2lib)
# exiv2 0.27's API hands out std::auto_ptr.
set_source_files_properties(src/io/drone_metadata.cpp PROPERTIES COMPILE_OPTIONS -Wno-deprecated-declarations)
skyreg_module(eval SOURCES src/eval/protocol.cpp src/eval/order_statistics.cpp src/eval/dataset_eval.cpp src/eval/report.cpp
              DEPS skyreg_io)

skyreg_module(recon SOURCES src/recon/focal.cpp src/recon/procrustes.cpp src/recon/reference.cpp src/recon/tile_reference.cpp
                           src/recon/pointmaps.cpp
              DEPS skyreg_io Eigen3::Eigen)

find_package(embree 3 REQUIRED)
skyreg_module(raycast SOURCES src/raycast/scene.cpp DEPS skyreg_core Eigen3::Eigen)
target_link_libraries(skyreg_raycast PRIVATE embree)

skyreg_module(match SOURCES src/match/homography.cpp src/match/pnp_dem.cpp src/match/reference_surface.cpp
                            src/match/descriptor_matching.cpp src/match/knn.cpp
              src/match/render_matching.cpp src/match/prepared_reference.cpp src/match/p3p.cpp
              DEPS skyreg_recon skyreg_raycast opencv_features2d opencv_calib3d)
find_package(opengv REQUIRED)  # P3P (src/match/p3p.cpp)
target_link_libraries(skyreg_match PRIVATE opengv)
# Descriptor matching's products on the system BLAS (OpenBLAS, see install-deps.sh) through Eigen.
find_package(BLAS REQUIRED)
target_link_libraries(skyreg_match PRIVATE BLAS::BLAS)
set_source_files_properties(src/match/descriptor_matching.cpp src/match/knn.cpp PROPERTIES COMPILE_DEFINITIONS EIGEN_USE_BLAS)
# knn.cpp scans the BLAS's products on OpenMP's threads: OpenBLAS's OpenMP build (install-deps.sh)
# leaves them spinning after each product, and a second pool of threads would share the cores with
# them (bench_recon BM_KnnMatch8000x8000, the two builds interleaved: 211-219 ms on std::threads, 179-199 ms).
find_package(OpenMP REQUIRED)
target_link_libraries(skyreg_match PRIVATE OpenMP::OpenMP_CXX)

skyreg_module(pipeline SOURCES src/pipeline/register.cpp src/pipeline/outputs.cpp src/pipeline/metadata_check.cpp
              DEPS skyreg_match skyreg_eval)

skyreg_module(synth SOURCES src/synth/world.cpp src/synth/texture.cpp src/synth/render.cpp src/synth/cameras.cpp
                            src/synth/generator.cpp src/synth/sensor.cpp src/synth/epoch.cpp
              DEPS skyreg_raycast skyreg_io)

# LAS reading/writing and LiDAR surface meshes. CGAL (header-only, with its -frounding-math) stays
# private to this module: only src/dataset/surface.cpp includes it.
find_package(CGAL REQUIRED)
skyreg_module(dataset SOURCES src/dataset/las.cpp src/dataset/laz.cpp src/dataset/surface.cpp src/dataset/cameras.cpp src/dataset/builder.cpp
              DEPS skyreg_raycast skyreg_geo skyreg_io)
target_link_libraries(skyreg_dataset PRIVATE CGAL::CGAL PROJ::proj)

# The network (libtorch). Only the model (and later train) module includes torch: one such file
# costs ~15 s to compile here. The configuration parser is torch-free so fuzzers and tools use it alone.
option(SKYREG_WITH_TORCH "Build the libtorch network module (model)" ON)
# Training pairs and their ground-truth point maps (torch-free; the loop itself is in `train`).
skyreg_module(train_data SOURCES src/train/data.cpp DEPS skyreg_recon skyreg_io)
skyreg_module(model_config SOURCES src/model/config.cpp src/model/weights_info.cpp
              DEPS skyreg_io nlohmann_json::nlohmann_json)
if(SKYREG_WITH_TORCH)
  find_package(Torch REQUIRED)
  skyreg_module(model SOURCES src/model/mast3r.cpp src/model/tensor_io.cpp src/model/preprocess.cpp
                              src/model/backbones.cpp src/model/runner.cpp src/model/cpu_allocator.cpp
                DEPS skyreg_model_config skyreg_recon ${TORCH_LIBRARIES})
  # Learned local features (ALIKED) on the shipped weights, for homography and pnp-dem.
  skyreg_module(features SOURCES src/features/aliked.cpp src/features/hardtfeat.cpp src/features/patches.cpp src/features/learned_detectors.cpp DEPS skyreg_model skyreg_match)
  # The weights: the source tree's models/, or an installed copy found from the plugin's own folder.
  file(RELATIVE_PATH SKYREG_MODELS_FROM_LIB "${CMAKE_INSTALL_FULL_LIBDIR}/skyreg"
       "${CMAKE_INSTALL_FULL_DATADIR}/skyreg/models")
  target_compile_definitions(skyreg_features PRIVATE SKYREG_MODELS_DIR="${PROJECT_SOURCE_DIR}/models"
                                                     SKYREG_MODELS_FROM_LIB="${SKYREG_MODELS_FROM_LIB}"
                                                     SKYREG_PLUGIN_BUILT_FILE="${PROJECT_BINARY_DIR}/libskyreg_torch.so")
  # Training: loss, schedule, loop, checkpoints, c10d (Gloo) data parallelism.
  skyreg_module(train SOURCES src/train/loss.cpp src/train/trainer.cpp src/train/distributed.cpp
                DEPS skyreg_model skyreg_train_data skyreg_pipeline)
  # The CLI opens the network as a plugin on first use (include/skyreg/model/plugin.hpp): libtorch's
  # start-up cost stays out of every other command.
  add_library(skyreg_torch MODULE src/model/plugin.cpp)
  target_link_libraries(skyreg_torch PRIVATE skyreg_model skyreg_train skyreg_features skyreg_warnings)
  set_target_properties(skyreg_torch PROPERTIES PREFIX "lib" LIBRARY_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}
                                                CXX_VISIBILITY_PRESET hidden)
  target_link_options(skyreg_torch PRIVATE -Wl,--exclude-libs,ALL)
  # Opens the plugin (torch-free): the CLI's, and programs' of their own that link skyreg.
  skyreg_module(torch_loader SOURCES src/model/plugin_loader.cpp DEPS skyreg_match ${CMAKE_DL_LIBS})
  file(RELATIVE_PATH SKYREG_PLUGIN_FROM_BIN "${CMAKE_INSTALL_FULL_BINDIR}" "${CMAKE_INSTALL_FULL_LIBDIR}/skyreg")
  # The plugin and its loader must be one build: the same version, compiler and interface headers.
  # Every header (the structs that cross reach far), and the libraries whose types cross.
  file(GLOB_RECURSE SKYREG_PLUGIN_HEADERS CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/include/skyreg/*.hpp)
  list(SORT SKYREG_PLUGIN_HEADERS)
  set(headers_text "")
  foreach(h ${SKYREG_PLUGIN_HEADERS})
    file(SHA1 ${h} sha)
    string(APPEND headers_text "${sha}")
    set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${h})  # an edit reconfigures
  endforeach()
  string(SHA1 headers_sha "${headers_text}")
  string(SUBSTRING ${headers_sha} 0 12 headers_sha)
  set(SKYREG_PLUGIN_BUILD "skyreg ${PROJECT_VERSION}, ${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION}, OpenCV ${OpenCV_VERSION}, Eigen ${Eigen3_VERSION}, headers ${headers_sha}")
  target_compile_definitions(skyreg_torch PRIVATE SKYREG_PLUGIN_BUILD="${SKYREG_PLUGIN_BUILD}")
  target_compile_definitions(skyreg_torch_loader PRIVATE SKYREG_PLUGIN_FROM_BIN="${SKYREG_PLUGIN_FROM_BIN}"
                                                         SKYREG_PLUGIN_BUILD="${SKYREG_PLUGIN_BUILD}")
endif()

add_executable(skyreg apps/skyreg/main.cpp apps/skyreg/cmd_gps.cpp apps/skyreg/cmd_eval.cpp
               apps/skyreg/cmd_info.cpp apps/skyreg/cmd_synth.cpp apps/skyreg/cmd_intrinsics.cpp
               apps/skyreg/cmd_register.cpp apps/skyreg/cmd_build.cpp apps/skyreg/options.cpp)
target_link_libraries(skyreg PRIVATE skyreg_eval skyreg_synth skyreg_recon skyreg_pipeline skyreg_dataset CLI11::CLI11 skyreg_warnings)
if(SKYREG_WITH_TORCH)
  target_sources(skyreg PRIVATE apps/skyreg/cmd_model.cpp apps/skyreg/cmd_train.cpp)
  target_link_libraries(skyreg PRIVATE skyreg_model_config skyreg_torch_loader)
  target_compile_definitions(skyreg PRIVATE SKYREG_WITH_TORCH)
  add_dependencies(skyreg skyreg_torch)
endif()
set_target_properties(skyreg PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
target_compile_definitions(skyreg PRIVATE SKYREG_VERSION="${PROJECT_VERSION}")

if(SKYREG_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(SKYREG_BUILD_BENCH)
  add_subdirectory(bench)
endif()
add_subdirectory(fuzz)

# cmake --install (make install): the CLI and its plugin, the weights, the libraries with their
# headers and a CMake package, find_package(skyreg) (docs/library.md). Libraries are static; the
# package finds what they link. The torch modules stay inside the plugin (skyreg::torch_loader opens it).
set(SKYREG_LIBRARIES core geo camera io eval recon raycast match pipeline synth dataset train_data model_config)
if(SKYREG_WITH_TORCH)
  list(APPEND SKYREG_LIBRARIES torch_loader)
  install(TARGETS skyreg_torch LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}/skyreg)
endif()
list(TRANSFORM SKYREG_LIBRARIES PREPEND skyreg_ OUTPUT_VARIABLE SKYREG_LIBRARY_TARGETS)
add_library(skyreg_all INTERFACE)  # skyreg::skyreg, every library
target_link_libraries(skyreg_all INTERFACE ${SKYREG_LIBRARY_TARGETS})
set_target_properties(skyreg_all PROPERTIES EXPORT_NAME skyreg)
install(TARGETS skyreg RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS ${SKYREG_LIBRARY_TARGETS} skyreg_all EXPORT skyregTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/skyreg DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}
        # the torch modules' own headers (those modules are in the plugin, not installed)
        PATTERN aliked.hpp EXCLUDE PATTERN hardtfeat.hpp EXCLUDE PATTERN mast3r.hpp EXCLUDE
        PATTERN preprocess.hpp EXCLUDE PATTERN tensor_io.hpp EXCLUDE PATTERN trainer.hpp EXCLUDE
        PATTERN backbones.hpp EXCLUDE PATTERN runner.hpp EXCLUDE PATTERN learned_detectors.hpp EXCLUDE
        PATTERN patches.hpp EXCLUDE)
install(DIRECTORY models/ DESTINATION ${CMAKE_INSTALL_DATADIR}/skyreg/models)
install(PROGRAMS tools/convert_checkpoint.py scripts/install-deps.sh DESTINATION ${CMAKE_INSTALL_DATADIR}/skyreg/tools)
install(EXPORT skyregTargets NAMESPACE skyreg:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/skyreg)
include(CMakePackageConfigHelpers)
configure_package_config_file(cmake/skyregConfig.cmake.in ${PROJECT_BINARY_DIR}/skyregConfig.cmake
                              INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/skyreg)
write_basic_package_version_file(${PROJECT_BINARY_DIR}/skyregConfigVersion.cmake COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/skyregConfig.cmake ${PROJECT_BINARY_DIR}/skyregConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/skyreg)

# The batched Haversine kernel is written to vectorise: -O3 turns the vectoriser fully on and
# -fno-math-errno lets sqrt become one instruction (nothing in skyreg reads errno); no FMA contraction,
# so equal inputs give exactly 0 as in the reference (a*k - b*k fused keeps a rounding residue).
set_source_files_properties(src/geo/distance.cpp PROPERTIES COMPILE_OPTIONS "-O3;-fno-math-errno;-ffp-contract=off")
