add_library(covor_ranging
  src/uwb_simulator.cc
  src/line_protocols.cc
  src/linktrack.cc
  src/pipe_source.cc
  src/range_source.cc
  src/serial_source.cc
  src/device_clock.cc
  src/uwb_fit.cc)
add_library(covor::ranging ALIAS covor_ranging)
target_include_directories(covor_ranging PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(covor_ranging PUBLIC covor::fusion Eigen3::Eigen spdlog::spdlog)
covor_warnings(covor_ranging)

add_executable(covor-uwb-fit tools/uwb_fit_main.cc)
target_link_libraries(covor-uwb-fit PRIVATE covor::ranging nlohmann_json::nlohmann_json)
covor_warnings(covor-uwb-fit)
install(TARGETS covor-uwb-fit RUNTIME DESTINATION bin)
