add_library(covor_vo
  src/trajectory_io.cc
  src/simulated_vo.cc)
add_library(covor::vo ALIAS covor_vo)
target_include_directories(covor_vo PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(covor_vo PUBLIC covor::fusion)
covor_warnings(covor_vo)
