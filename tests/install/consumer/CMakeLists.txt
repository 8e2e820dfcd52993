# A program of a user's own built against an installed skyreg (tests/install/check_install.sh):
# what docs/library.md shows.
cmake_minimum_required(VERSION 3.18)
project(skyreg_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(skyreg 0.1 CONFIG REQUIRED)
add_executable(register_demo register_demo.cpp)
target_link_libraries(register_demo PRIVATE skyreg::skyreg)
