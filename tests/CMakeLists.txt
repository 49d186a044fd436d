find_package(GTest REQUIRED)
include(GoogleTest)

function(covor_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE GTest::gtest GTest::gmock GTest::gtest_main)
  covor_warnings(${name})
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
    PROPERTIES ENVIRONMENT "COVOR_SOURCE_DIR=${PROJECT_SOURCE_DIR};COVOR_SHARED_DATA=${PROJECT_SOURCE_DIR}/../shared/data")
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
