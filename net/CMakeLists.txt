# net: RAII over the Cyclone DDS C API, message conversions.
add_library(covor_net src/clock_sync.cc src/cyclone_config.cc src/dds.cc src/messages.cc src/peer_liveness.cc src/pose_output.cc
  src/ros_odometry.cc src/tf_output.cc
  src/radio_budget.cc)
add_library(covor::net ALIAS covor_net)
target_include_directories(covor_net PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(covor_net PUBLIC covor_msgs CycloneDDS::ddsc covor::fusion covor::ranging)
covor_warnings(covor_net)

# DDS Security plugins (authentication, access control, crypto): Debian keeps
# them beside libddsc in a private directory.
find_path(COVOR_DDS_SECURITY_DIR libdds_security_auth.so
  PATHS /usr/lib/${CMAKE_LIBRARY_ARCHITECTURE}/libddsc0debian
        /usr/lib/${CMAKE_LIBRARY_ARCHITECTURE} /usr/local/lib
  DOC "directory of Cyclone DDS's security plugins")
if(NOT COVOR_DDS_SECURITY_DIR)
  message(WARNING "Cyclone DDS security plugins not found: secure swarms (dds_security) will fail to start")
  set(COVOR_DDS_SECURITY_DIR "/usr/lib/${CMAKE_LIBRARY_ARCHITECTURE}/libddsc0debian")
endif()
target_compile_definitions(covor_net PRIVATE COVOR_DDS_SECURITY_DIR="${COVOR_DDS_SECURITY_DIR}")
