find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio video calib3d features2d)
add_library(covor_vo
  src/trajectory_io.cc
  src/text_rows.cc
  src/simulated_vo.cc
  src/external_odometry.cc
  src/frame_source.cc
  src/kitti_folder.cc
  src/undistorter.cc
  src/live_camera.cc
  src/mono_vo.cc
  src/local_ba.cc
  src/renderer.cc)
add_library(covor::vo ALIAS covor_vo)
target_include_directories(covor_vo PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_include_directories(covor_vo SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_link_libraries(covor_vo PUBLIC covor::fusion ${OpenCV_LIBS})
covor_warnings(covor_vo)

add_executable(covor-vo tools/vo_main.cc)
target_link_libraries(covor-vo PRIVATE covor::vo covor::config)  # config/cli.h
covor_warnings(covor-vo)
install(TARGETS covor-vo RUNTIME DESTINATION bin)
