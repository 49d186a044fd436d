// The tests' main: each test process gets a temporary directory of its own.
//
// ctest runs every test case in a process of its own, several at once, and a
// second suite (a CI clone next to a developer's build) may run beside it.
// Tests name their scratch files under std::filesystem::temp_directory_path(),
// which reads $TMPDIR: pointing it at a fresh directory here keeps two
// processes from writing the same file, whatever names the tests choose.
#include <gtest/gtest.h>
#include <stdlib.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <system_error>

int main(int argc, char** argv) {
  testing::InitGoogleTest(&argc, argv);
  const char* base = std::getenv("TMPDIR");
  std::string tmpl = std::string(base && *base ? base : "/tmp") + "/covor-test-XXXXXX";
  const char* dir = ::mkdtemp(tmpl.data());
  if (!dir) {
    std::perror("covor tests: mkdtemp");
    return 1;
  }
  ::setenv("TMPDIR", dir, 1);
  const bool keep = std::getenv("COVOR_KEEP_TEST_TMP") != nullptr;
  if (keep) std::printf("temporary directory: %s (kept: COVOR_KEEP_TEST_TMP)\n", dir);
  const int rc = RUN_ALL_TESTS();
  if (!keep) {
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
  }
  return rc;
}
