find_package(benchmark REQUIRED)
add_executable(bench_eval bench_eval.cpp)
target_link_libraries(bench_eval PRIVATE skyreg_eval benchmark::benchmark)
