add_library(covor_agent
  src/scenario.cc
  src/replay.cc
  src/agent_config.cc
  src/agent_node.cc
  src/replica.cc
  src/linger.cc
  src/odometry_segment.cc
  src/swarm_link.cc
  src/journal.cc
  src/output_files.cc
  src/ceres_log.cc
  src/dds_log.cc
  src/dds_check.cc
  src/credential_dates.cc
  src/watchdog.cc
  src/device_probe.cc
  src/input_check.cc
  src/service_check.cc
  src/service_unit.cc
  src/text_file.cc
  src/range_report.cc
  src/status_json.cc)
add_library(covor::agent ALIAS covor_agent)
target_include_directories(covor_agent PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(covor_agent PUBLIC covor::fusion covor::vo covor::ranging covor::config covor::net
  nlohmann_json::nlohmann_json spdlog::spdlog Threads::Threads)
target_link_libraries(covor_agent PRIVATE glog::glog)  # CeresLogRoute; Ceres itself links it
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

find_package(PkgConfig REQUIRED)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
add_executable(covor-agent src/agent_main.cc)
target_link_libraries(covor-agent PRIVATE covor::agent PkgConfig::SYSTEMD)
# The installed unit's configuration (config/CMakeLists.txt): --check on it
# also says what the unit's sandbox keeps out of reach.
target_compile_definitions(covor-agent PRIVATE COVOR_UNIT_CONFIG="${CMAKE_INSTALL_FULL_SYSCONFDIR}/covor/agent.json"
  COVOR_UNIT_FILE="${CMAKE_INSTALL_PREFIX}/lib/systemd/system/covor-agent.service")
covor_warnings(covor-agent)
install(TARGETS covor-agent RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

add_executable(covor-journal src/journal_main.cc)
target_link_libraries(covor-journal PRIVATE covor::agent)
covor_warnings(covor-journal)
install(TARGETS covor-journal RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

add_executable(covor-swarm-report src/swarm_report_main.cc)
target_link_libraries(covor-swarm-report PRIVATE covor::agent)
covor_warnings(covor-swarm-report)

add_executable(covor-pose-echo src/pose_echo_main.cc)
target_link_libraries(covor-pose-echo PRIVATE covor::net covor::config)
covor_warnings(covor-pose-echo)
install(TARGETS covor-pose-echo RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

add_executable(covor-odom-publish src/odom_publish_main.cc)
target_link_libraries(covor-odom-publish PRIVATE covor::net covor::vo covor::config)
covor_warnings(covor-odom-publish)
if(COVOR_SANITIZE)
  # The tests' sanitizer suppressions (third-party libraries: Cyclone DDS's
  # races that TSan cannot see through) in the daemon and the DDS tools that
  # the tests run too, so that a swarm of sanitizer-built agents
  # (scripts/swarm-sim with COVOR_BUILD_DIR) and the two-process tests report
  # what the in-process tests would.
  foreach(t covor-agent covor-pose-echo covor-odom-publish)
    target_sources(${t} PRIVATE ${PROJECT_SOURCE_DIR}/tests/lsan_suppressions.cc)
  endforeach()
endif()
install(TARGETS covor-odom-publish RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
