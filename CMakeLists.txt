cmake_minimum_required(VERSION 3.25)
project(covor VERSION 0.2.15 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(COVOR_WERROR "Treat warnings as errors" OFF)
option(COVOR_BUILD_TESTS "Build tests" ON)
option(COVOR_BUILD_BENCHMARKS "Build benchmarks" ON)
set(COVOR_SANITIZE "" CACHE STRING
    "Sanitizers for every CoVOR target, e.g. address,undefined (empty: none)")

if(COVOR_SANITIZE)
  # Applied to CoVOR's own code only; the Debian libraries are not instrumented.
  add_compile_options(-fsanitize=${COVOR_SANITIZE} -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=${COVOR_SANITIZE})
  # Eigen stops trusting glibc's 16-byte aligned malloc under ASan and frees
  # with its own aligned_free, but Ceres (not instrumented) allocates with
  # plain malloc: matrices passing between them would be freed wrongly.
  add_compile_definitions(EIGEN_MALLOC_ALREADY_ALIGNED=1)
  if(COVOR_SANITIZE MATCHES "fuzzer")
    # Coverage of CoVOR's code only (tests/fuzz/coverage_ignorelist.txt).
    add_compile_options(-fsanitize-coverage-ignorelist=${PROJECT_SOURCE_DIR}/tests/fuzz/coverage_ignorelist.txt)
  endif()
endif()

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
find_package(CycloneDDS REQUIRED)

add_compile_definitions(COVOR_VERSION="${PROJECT_VERSION}")

add_subdirectory(idl)
add_subdirectory(fusion)
add_subdirectory(vo)
add_subdirectory(ranging)
add_subdirectory(config)
add_subdirectory(net)
add_subdirectory(agent)

if(COVOR_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(COVOR_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
