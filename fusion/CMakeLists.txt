# fusion: pure maths (Eigen + Ceres). No threads, I/O, DDS, OpenCV or logging.
add_library(covor_fusion
  src/factors.cc
  src/swarm_graph.cc
  src/solver.cc
  src/metrics.cc
  src/range_residuals.cc)
add_library(covor::fusion ALIAS covor_fusion)
target_include_directories(covor_fusion PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(covor_fusion PUBLIC Eigen3::Eigen Ceres::ceres)
covor_warnings(covor_fusion)
