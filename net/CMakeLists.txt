# net: RAII over the Cyclone DDS C API, message conversions.
add_library(covor_net src/dds.cc src/messages.cc)
add_library(covor::net ALIAS covor_net)
target_include_directories(covor_net PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(covor_net PUBLIC covor_msgs CycloneDDS::ddsc covor::fusion covor::ranging)
covor_warnings(covor_net)
