# The network, the loss and the process group only, against any libtorch (a CUDA one from PyTorch's
# wheel on a device machine): what scripts/gpu-check.sh builds where none of the registration
# modules' libraries (GDAL, OpenCV, PROJ, ...) are installed. Header-only Eigen and nlohmann-json
# come from SKYREG_THIRD_PARTY (a folder with eigen3/ and nlohmann/) or the system.
cmake_minimum_required(VERSION 3.18)
project(skyreg_gpu_check CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Torch REQUIRED)
set(ROOT ${CMAKE_CURRENT_SOURCE_DIR}/..)
set(SKYREG_THIRD_PARTY "" CACHE PATH "folder holding eigen3/ and nlohmann/ headers")

add_executable(gpu_check
  gpu_check.cpp no_pth.cpp
  ${ROOT}/src/core/error.cpp ${ROOT}/src/core/fs.cpp ${ROOT}/src/core/memory.cpp
  ${ROOT}/src/io/ndarray.cpp ${ROOT}/src/io/safetensors.cpp ${ROOT}/src/io/checkpoint.cpp
  ${ROOT}/src/model/mast3r.cpp ${ROOT}/src/model/config.cpp ${ROOT}/src/model/tensor_io.cpp
  ${ROOT}/src/train/loss.cpp ${ROOT}/src/train/distributed.cpp)
target_include_directories(gpu_check PRIVATE ${ROOT}/include)
if(SKYREG_THIRD_PARTY)
  target_include_directories(gpu_check SYSTEM PRIVATE ${SKYREG_THIRD_PARTY}/eigen3 ${SKYREG_THIRD_PARTY})
else()
  find_package(Eigen3 3.3 REQUIRED NO_MODULE)
  find_package(nlohmann_json 3 REQUIRED)
  target_link_libraries(gpu_check PRIVATE Eigen3::Eigen nlohmann_json::nlohmann_json)
endif()
target_link_libraries(gpu_check PRIVATE ${TORCH_LIBRARIES})
# A CUDA libtorch from PyTorch's wheel is built with NCCL; its c10d headers show it only under this.
if(TORCH_CUDA_LIBRARIES OR TARGET torch_cuda)
  target_compile_definitions(gpu_check PRIVATE USE_C10D_NCCL)
endif()
