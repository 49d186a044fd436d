// Where the tests find their data.
#pragma once

#include <cstdlib>
#include <string>

namespace covor::test {

/// The repository (COVOR_SOURCE_DIR, set by ctest).
inline std::string sourceDir() {
  const char* d = std::getenv("COVOR_SOURCE_DIR");
  return d ? d : ".";
}

/// The large real data sets: $COVOR_SHARED_DATA, else the directory CMake
/// found (COVOR_SHARED_DATA_DIR), else ../shared/data next to the repository.
inline std::string sharedDataDir() {
  if (const char* d = std::getenv("COVOR_SHARED_DATA")) return d;
#ifdef COVOR_SHARED_DATA_DIR
  return COVOR_SHARED_DATA_DIR;
#else
  return sourceDir() + "/../shared/data";
#endif
}

}  // namespace covor::test
