find_package(benchmark REQUIRED)
add_executable(bench_fusion bench_fusion.cc)
target_link_libraries(bench_fusion PRIVATE covor::agent benchmark::benchmark)
target_compile_definitions(bench_fusion PRIVATE COVOR_DATA_DIR="${PROJECT_SOURCE_DIR}/data")
covor_warnings(bench_fusion)

add_executable(bench_ranging bench_ranging.cc)
target_link_libraries(bench_ranging PRIVATE covor::ranging benchmark::benchmark)
covor_warnings(bench_ranging)

add_executable(bench_camera bench_camera.cc)
target_link_libraries(bench_camera PRIVATE covor::vo benchmark::benchmark)
covor_warnings(bench_camera)
