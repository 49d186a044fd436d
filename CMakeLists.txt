cmake_minimum_required(VERSION 3.25)
project(covor VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(COVOR_WERROR "Treat warnings as errors" OFF)
option(COVOR_BUILD_TESTS "Build tests" ON)
option(COVOR_BUILD_BENCHMARKS "Build benchmarks" ON)

# Per-target warnings (not global), so third-party headers are not affected.
function(covor_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wconversion)
  if(COVOR_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Ceres REQUIRED)
find_package(spdlog REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(Threads REQUIRED)

add_compile_definitions(COVOR_VERSION="${PROJECT_VERSION}")

add_subdirectory(fusion)
add_subdirectory(config)
add_subdirectory(vo)
add_subdirectory(ranging)
add_subdirectory(agent)

if(COVOR_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(COVOR_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
