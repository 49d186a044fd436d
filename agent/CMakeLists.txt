add_library(covor_agent
  src/scenario.cc
  src/replay.cc)
add_library(covor::agent ALIAS covor_agent)
target_include_directories(covor_agent PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(covor_agent PUBLIC covor::fusion covor::vo covor::ranging covor::config
  nlohmann_json::nlohmann_json)
covor_warnings(covor_agent)

include(GNUInstallDirs)
add_executable(covor-replay src/replay_main.cc)
target_link_libraries(covor-replay PRIVATE covor::agent spdlog::spdlog)
target_compile_definitions(covor-replay PRIVATE
  COVOR_DATA_DIR="${PROJECT_SOURCE_DIR}/data"
  COVOR_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  COVOR_INSTALLED_DATA_DIR="${CMAKE_INSTALL_FULL_DATADIR}/covor")
covor_warnings(covor-replay)
install(TARGETS covor-replay RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY ${PROJECT_SOURCE_DIR}/data/ DESTINATION ${CMAKE_INSTALL_DATADIR}/covor)

add_executable(covor-lias-fuse src/lias_main.cc)
target_link_libraries(covor-lias-fuse PRIVATE covor::agent)
covor_warnings(covor-lias-fuse)
