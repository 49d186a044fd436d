find_package(GTest REQUIRED)
include(GoogleTest)

# The large real data stays outside the repository, in shared/data next to the
# clone (or a level or two further up); $COVOR_SHARED_DATA or
# -DCOVOR_SHARED_DATA_DIR=... point elsewhere.
if(DEFINED ENV{COVOR_SHARED_DATA})
  set(_covor_shared "$ENV{COVOR_SHARED_DATA}")
else()
  set(_covor_shared "${PROJECT_SOURCE_DIR}/../shared/data")
  foreach(up "../.." "../../..")
    if(NOT EXISTS "${_covor_shared}" AND EXISTS "${PROJECT_SOURCE_DIR}/${up}/shared/data")
      get_filename_component(_covor_shared "${PROJECT_SOURCE_DIR}/${up}/shared/data" ABSOLUTE)
    endif()
  endforeach()
endif()
set(COVOR_SHARED_DATA_DIR "${_covor_shared}" CACHE PATH "real data sets used by the tests (SOURCE.md in each)")
if(NOT EXISTS "${COVOR_SHARED_DATA_DIR}")
  message(WARNING "no shared data at ${COVOR_SHARED_DATA_DIR}: the tests on real data will fail "
                  "(set COVOR_SHARED_DATA, or COVOR_ALLOW_MISSING_DATA=1 to skip them)")
endif()

function(covor_test name)
  # test_main.cc: a temporary directory of its own for each test process.
  add_executable(${name} ${ARGN} test_main.cc)
  if(COVOR_SANITIZE)
    target_sources(${name} PRIVATE lsan_suppressions.cc)
  endif()
  target_link_libraries(${name} PRIVATE GTest::gtest GTest::gmock)
  covor_warnings(${name})
  # One variable only: gtest_discover_tests splits a ;-list of them into
  # separate properties. The shared data directory is compiled in (test_data.h).
  target_compile_definitions(${name} PRIVATE COVOR_SHARED_DATA_DIR="${COVOR_SHARED_DATA_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
    PROPERTIES ENVIRONMENT "COVOR_SOURCE_DIR=${PROJECT_SOURCE_DIR}")
endfunction()

covor_test(test_sim3 test_sim3.cc)
target_link_libraries(test_sim3 PRIVATE covor::fusion)

covor_test(test_factors test_factors.cc)
target_link_libraries(test_factors PRIVATE covor::fusion)

covor_test(test_graph test_graph.cc)
target_link_libraries(test_graph PRIVATE covor::agent)

covor_test(test_replay test_replay.cc)
target_link_libraries(test_replay PRIVATE covor::agent)

covor_test(test_ranging test_ranging.cc)
target_link_libraries(test_ranging PRIVATE covor::ranging util)

covor_test(test_uwb_fit test_uwb_fit.cc)
target_link_libraries(test_uwb_fit PRIVATE covor::ranging covor::fusion)

add_executable(covor-rogue-peer rogue_peer.cc)
target_link_libraries(covor-rogue-peer PRIVATE covor::net)
covor_warnings(covor-rogue-peer)

covor_test(test_clock_sync test_clock_sync.cc)
target_link_libraries(test_clock_sync PRIVATE covor::net)
covor_test(test_peer_liveness test_peer_liveness.cc)
target_link_libraries(test_peer_liveness PRIVATE covor::net)
covor_test(test_radio_budget test_radio_budget.cc)
target_link_libraries(test_radio_budget PRIVATE covor::net)

covor_test(test_ceres_log test_ceres_log.cc)
target_link_libraries(test_ceres_log PRIVATE covor::agent)

covor_test(test_agent test_agent.cc)
target_link_libraries(test_agent PRIVATE covor::agent)

covor_test(test_input_check test_input_check.cc)
target_link_libraries(test_input_check PRIVATE covor::agent)
if(COVOR_SANITIZE)
  target_sources(test_input_check PRIVATE asan_slow_unwind.cc)  # it opens videos too
endif()

covor_test(test_stages test_stages.cc)
target_link_libraries(test_stages PRIVATE covor::agent)

# DDS domain ids: one per test, as tests run in parallel (ctest -j): 101-105
# and 110 the swarms below, 106 AgentNode.ThreeAgentsInOneProcessAgree, 107
# sigterm_test.sh, 108 AgentNode.RefusedCredentialsFailTheStart, 109
# vo_agent_test.sh, 111 AgentNode.ARestartAfterThePeersLeftLosesNothing, 112
# vo_restart_test.sh, 113 DdsLogRoute (refused before it opens), 114
# AgentNode.RunsTheBuiltInVoOnALiveDistortedCamera, 115
# AgentNode.AMissingCameraIsRetriedAndStopsCleanly, 116
# AgentNode.RunsTheBuiltInVoOnADistortedVideoFile, 117 agent_cli_test.sh, 118
# AgentNode.PublishesItsFusedPoseForTheRobotsOwnConsumers, 119 the pose wire
# check, 120 Dds.ANetworkConfigurationIsOneCycloneTakes, 122 pose_echo_test.sh,
# 123 Messages.EachSwarmMessageHasTheWireSizeDocumented, 124
# AgentNode.EachAgentMeasuresItsPeersClockOffset, 125 swarm_clock_offset, 126
# swarm_two_hosts, 127 restore_window_test.sh, 128
# SwarmLink.PublishesEachKeyOnceAnnouncesItAndServesRepairs, 129 swarm_lossy_network,
# 134 swarm_10_agents_sparse, 135 AgentNode.RunsTheBuiltInVoOnALiveGStreamerPipeline,
# 136 full_disk_test.sh, 137 AgentNode.ReadsALiveUwbDeviceOnASerialPort, 138
# device_probe_test.sh (its configurations; the probe opens no DDS), 139
# sync_failure_test.sh, 180 RosPoseInput.TakesWhatReliableAndBestEffortPublishersSend,
# 181 (and 182, its pose output) AgentNode.FusesAnotherVosOdometryFromARos2Topic,
# 183 DeviceProbe.ReadsAnOdometryTopicAndNamesStampsOnAnotherClock, 184
# RosPoseInput.ReadsTheBytesThatRos2Writes, 185
# AgentNode.ARestartResumesTheOdometryTopicAfterTheJournal, 186 odom_topic_test.sh, 187
# and 188 AgentNode.PublishesTheTransformThatCorrectsAMetricVio, 189 real_vo_topic_test.sh,
# 190 foreign_dds_test.sh, 191
# RosPoseInput.MatchesByTypeNameAndRefusesAnotherDataRepresentation, 192
# SwarmLink.WhenDdsTakesWritesAgainWhatWaitedGoesOutInOrderAndTheAgentIsDone, 193
# swarm_radio_drain, 194 and 195 agent_cli_test.sh (the participant indices held), 196
# AgentNode.ARestartReLinksWhenTheKeptSegmentIsNoPlausiblePose, 197
# AgentNode.APeerThatCannotHearItsRepairsHoldsNobody, 198
# SwarmLink.APeerThatStopsHearingUsIsFoundOneWayAndAgainWhenItHears, 199 agent_cli_test.sh
# (the odometry topic's domain, which it never opens), 200 and 201
# SwarmLink.ALeaveEndsOnceEveryPeerThatHearsUsAnsweredTheLastStatus, 202 and
# 203 DdsCheck.CycloneSaysWhatItMakesOfEachConfiguration, 204 agent_cli_test.sh
# (a configuration Cyclone refuses), 205
# DdsCheck.TheSecurityPluginsSayWhatTheyMakeOfTheCredentials (a participant that
# reaches no one), 206 and 207 the clock-offset stages in test_stages, 208
# journal_tool_test.sh, 209 AgentNode.TakesRangesThatAnotherProgramWritesToANamedPipe,
# 210 AgentNode.ReadsANooploopLinkTrackModulesBinaryFrames. `covor-agent --check` opens each domain of
# its configuration without a participant (nothing is sent), and deletes it.
# Multi-process swarms on loopback (each in its own DDS domain and, as root, its own netns).
add_test(NAME swarm_3_agents COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/swarm_test.sh ${PROJECT_SOURCE_DIR}
         ${PROJECT_BINARY_DIR} three --agents 3 --rate 20 --domain 101 --census)
add_test(NAME swarm_kill_restart COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/swarm_test.sh ${PROJECT_SOURCE_DIR}
         ${PROJECT_BINARY_DIR} kill --agents 3 --rate 20 --domain 102 --kill-restart 2:4)
add_test(NAME swarm_late_join COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/swarm_test.sh ${PROJECT_SOURCE_DIR}
         ${PROJECT_BINARY_DIR} late --agents 3 --rate 20 --domain 103 --late-join 3:5)
add_test(NAME swarm_bad_samples COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/swarm_test.sh ${PROJECT_SOURCE_DIR}
         ${PROJECT_BINARY_DIR} rogue --agents 3 --rate 20 --domain 104 --rogue 6)
add_test(NAME swarm_secure_rogue COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/swarm_test.sh ${PROJECT_SOURCE_DIR}
         ${PROJECT_BINARY_DIR} secure --agents 3 --rate 20 --domain 105 --secure --rogue 6)
add_test(NAME swarm_secure_insider COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/swarm_test.sh ${PROJECT_SOURCE_DIR}
         ${PROJECT_BINARY_DIR} insider --agents 3 --rate 20 --domain 110 --secure --rogue 6 --rogue-as 2)
add_test(NAME swarm_clock_offset COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/swarm_test.sh ${PROJECT_SOURCE_DIR}
         ${PROJECT_BINARY_DIR} clock --agents 3 --rate 20 --domain 125 --clock-offset 3:0.01)
# Every agent's DDS drops a fifth of the datagrams it sends (Cyclone's XmitLossiness).
# Statuses every 0.5 s: a clock exchange needs a status each way, and at 2 s a
# pair has only 7-9 tries in the mission. Answered once (0.2.7), a pair once
# completed only one, and the test wants two; answered again until a newer
# status arrives (0.2.8), 4-7, of which 2-7 own statuses (exchanges counts
# those since 0.2.9; docs/clocks.md, "Loss").
add_test(NAME swarm_lossy_network COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/swarm_test.sh ${PROJECT_SOURCE_DIR}
         ${PROJECT_BINARY_DIR} lossy --agents 3 --rate 20 --domain 129 --loss 200 --status-period 0.5)
# A larger swarm, with DDS's sparse timing (docs/bandwidth.md, "Where the bytes go"):
# 9 peers, more than a status answers (net::kMaxStatusEchoes), so they are
# answered in turn, and every pair must still be measured twice.
add_test(NAME swarm_10_agents_sparse COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/swarm_test.sh ${PROJECT_SOURCE_DIR}
         ${PROJECT_BINARY_DIR} ten --agents 10 --rate 10 --domain 134 --dds-timing sparse --census)
# A radio narrower than the mission (radio_kbit_s paces the own samples): the
# backlog drains for about 9 s after the sources end, and the peers wait for it
# although linger_s is 5 s, since it keeps arriving (agent/linger.h; a fixed
# linger of 5 s left both replicas incomplete).
add_test(NAME swarm_radio_drain COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/swarm_test.sh ${PROJECT_SOURCE_DIR}
         ${PROJECT_BINARY_DIR} drain --agents 3 --rate 40 --domain 193 --radio-kbit-s 128 --linger 5)
set_tests_properties(swarm_3_agents swarm_kill_restart swarm_late_join swarm_bad_samples swarm_secure_rogue
                     swarm_secure_insider swarm_clock_offset swarm_lossy_network swarm_10_agents_sparse
                     swarm_radio_drain PROPERTIES
                     TIMEOUT 600)
# Two robots on two "hosts" (network namespaces and a veth pair, as root):
# dds_network with unicast peers and with multicast, nothing over loopback (126).
add_test(NAME swarm_two_hosts COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/two_hosts_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(swarm_two_hosts PROPERTIES TIMEOUT 480 RUN_SERIAL TRUE SKIP_RETURN_CODE 77)
add_test(NAME systemd_unit_verifies COMMAND systemd-analyze verify ${PROJECT_BINARY_DIR}/config/test/covor-agent.service)
# The unit's sandbox, as systemd-analyze rates it (0 safe .. 10 exposed): at
# most 2.5 (2.2 with the hardening of 0.2.11; 8.3 before).
add_test(NAME systemd_unit_exposure COMMAND systemd-analyze security --offline=yes --threshold=25
         ${PROJECT_BINARY_DIR}/config/test/covor-agent.service)

# Fuzz targets (tests/fuzz): on a deterministic corpus in the suite, and under
# libFuzzer with -DCOVOR_FUZZ=ON (clang; combine with -DCOVOR_SANITIZE=address,undefined).
add_library(covor_fuzz_targets STATIC fuzz/fuzz_graph.cc fuzz/fuzz_io.cc fuzz/fuzz_wire.cc fuzz/fuzz_odometry.cc
            fuzz/fuzz_link.cc)
target_link_libraries(covor_fuzz_targets PUBLIC covor::agent)
covor_warnings(covor_fuzz_targets)
covor_test(test_fuzz test_fuzz.cc)
target_link_libraries(test_fuzz PRIVATE covor_fuzz_targets)
option(COVOR_FUZZ "Build libFuzzer executables fuzz_<target> (needs clang)" OFF)
if(COVOR_FUZZ)
  foreach(t uwbLines swarmGraph wireSamples agentConfig trajectoryFile journalFile externalOdometry imageFolders rangeLog
          peerClocks serviceUnit configTexts)
    add_executable(fuzz_${t} fuzz/libfuzzer_main.cc)
    target_compile_definitions(fuzz_${t} PRIVATE COVOR_FUZZ_TARGET=${t})
    target_compile_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
    target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
    target_link_libraries(fuzz_${t} PRIVATE covor_fuzz_targets)
  endforeach()
endif()

covor_test(test_vo test_vo.cc)
target_link_libraries(test_vo PRIVATE covor::vo)
if(COVOR_SANITIZE)
  target_sources(test_vo PRIVATE asan_slow_unwind.cc)
endif()
add_test(NAME agent_builtin_vo_kitti06 COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/vo_agent_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(agent_builtin_vo_kitti06 PROPERTIES TIMEOUT 180 RUN_SERIAL TRUE
                     ENVIRONMENT "COVOR_SHARED_DATA=${COVOR_SHARED_DATA_DIR}")
add_test(NAME agent_clean_shutdown COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/sigterm_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(agent_clean_shutdown PROPERTIES TIMEOUT 120)
add_test(NAME agent_restore_window COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/restore_window_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(agent_restore_window PROPERTIES TIMEOUT 120 RUN_SERIAL TRUE)
add_test(NAME agent_full_disk COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/full_disk_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(agent_full_disk PROPERTIES TIMEOUT 120 SKIP_RETURN_CODE 77)
# A failed sync (EIO), by an LD_PRELOAD shim (139).
add_library(covor_fault_inject SHARED fault_inject.c)
target_link_libraries(covor_fault_inject PRIVATE ${CMAKE_DL_LIBS})
covor_warnings(covor_fault_inject)
add_test(NAME agent_journal_sync_failure COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/sync_failure_test.sh ${PROJECT_SOURCE_DIR}
         ${PROJECT_BINARY_DIR} $<TARGET_FILE:covor_fault_inject>)
set_tests_properties(agent_journal_sync_failure PROPERTIES TIMEOUT 120 SKIP_RETURN_CODE 77)
add_test(NAME agent_builtin_vo_restart COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/vo_restart_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(agent_builtin_vo_restart PROPERTIES TIMEOUT 180 RUN_SERIAL TRUE
                     ENVIRONMENT "COVOR_SHARED_DATA=${COVOR_SHARED_DATA_DIR}")

covor_test(test_journal test_journal.cc)
target_link_libraries(test_journal PRIVATE covor::agent)

covor_test(test_camera test_camera.cc)
target_link_libraries(test_camera PRIVATE covor::agent)
covor_test(test_uwb_device test_uwb_device.cc)
target_link_libraries(test_uwb_device PRIVATE covor::agent util)

covor_test(test_live_camera test_live_camera.cc)
target_link_libraries(test_live_camera PRIVATE covor::agent)

covor_test(test_dds_log test_dds_log.cc)
target_link_libraries(test_dds_log PRIVATE covor::agent)
add_test(NAME swarm_report_outputs COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/swarm_report_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(swarm_report_outputs PROPERTIES TIMEOUT 120)
add_test(NAME agent_command_line COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/agent_cli_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(agent_command_line PROPERTIES TIMEOUT 60)
add_test(NAME journal_tool COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/journal_tool_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(journal_tool PROPERTIES TIMEOUT 120)
add_test(NAME replay_command_line COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/replay_cli_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(replay_command_line PROPERTIES TIMEOUT 120)
# Every configuration key the parsers accept is in docs/configuration.md.
add_test(NAME config_reference COMMAND python3 ${CMAKE_CURRENT_SOURCE_DIR}/config_reference_test.py ${PROJECT_SOURCE_DIR})
add_test(NAME agent_device_probe COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/device_probe_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(agent_device_probe PROPERTIES TIMEOUT 90)
add_test(NAME agent_pose_echo COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/pose_echo_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(agent_pose_echo PROPERTIES TIMEOUT 90)
add_test(NAME agent_odometry_topic COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/odom_topic_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(agent_odometry_topic PROPERTIES TIMEOUT 120)
# A VO on Fast DDS or RTI Connext, spoken in RTPS by hand: the probe names its
# host and DDS, and takes or rejects its poses by publisher_host (190).
add_test(NAME agent_foreign_dds COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/foreign_dds_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(agent_foreign_dds PROPERTIES TIMEOUT 240)
add_test(NAME agent_real_vo_topic COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/real_vo_topic_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(agent_real_vo_topic PROPERTIES TIMEOUT 120)

covor_test(test_external_odometry test_external_odometry.cc)
target_link_libraries(test_external_odometry PRIVATE covor::agent)
