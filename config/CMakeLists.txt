add_library(covor_config src/json_config.cc)
add_library(covor::config ALIAS covor_config)
target_include_directories(covor_config PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(covor_config PUBLIC covor::fusion covor::ranging nlohmann_json::nlohmann_json)
covor_warnings(covor_config)

include(GNUInstallDirs)
# The installed unit, and a copy pointing at the build tree for systemd-analyze verify.
set(COVOR_AGENT_BIN ${CMAKE_INSTALL_FULL_BINDIR}/covor-agent)
set(COVOR_AGENT_CONFIG ${CMAKE_INSTALL_FULL_SYSCONFDIR}/covor/agent.json)
configure_file(covor-agent.service.in ${CMAKE_CURRENT_BINARY_DIR}/covor-agent.service @ONLY)
set(COVOR_AGENT_BIN ${PROJECT_BINARY_DIR}/agent/covor-agent)
set(COVOR_AGENT_CONFIG ${CMAKE_CURRENT_SOURCE_DIR}/swarm_sim_agent.json)
configure_file(covor-agent.service.in ${CMAKE_CURRENT_BINARY_DIR}/test/covor-agent.service @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/covor-agent.service DESTINATION lib/systemd/system)
install(FILES rover.json DESTINATION ${CMAKE_INSTALL_SYSCONFDIR}/covor RENAME agent.json)
install(FILES rover.json rover_vio.json swarm_sim_agent.json replay.json uwb_model_lias_mid.json
        DESTINATION ${CMAKE_INSTALL_DATADIR}/covor/config)
install(FILES ${PROJECT_SOURCE_DIR}/README.md DESTINATION ${CMAKE_INSTALL_DATADIR}/covor)
