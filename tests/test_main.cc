// The tests' main: each test process gets a temporary directory of its own.
//
// ctest runs every test case in a process of its own, several at once, and a
// second suite (a CI clone next to a developer's build) may run beside it.
// Tests name their scratch files under std::filesystem::temp_directory_path(),
// which reads $TMPDIR: pointing it at a fresh directory here keeps two
// processes from writing the same file, whatever names the tests choose.
#include <gtest/gtest.h>
#include <stdlib.h>
#include <sys/stat.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <string>
#include <system_error>

int main(int argc, char** argv) {
  testing::InitGoogleTest(&argc, argv);
  // A death test's child runs this main again: it keeps its parent's
  // directory, in which the test has put its files.
  const char* inherited = std::getenv("COVOR_TEST_TMPDIR");
  const char* tmpdir = std::getenv("TMPDIR");
  if (inherited && tmpdir && std::strcmp(inherited, tmpdir) == 0) return RUN_ALL_TESTS();

  std::string tmpl = std::string(tmpdir && *tmpdir ? tmpdir : "/tmp") + "/covor-test-XXXXXX";
  const char* dir = ::mkdtemp(tmpl.data());
  // Open to everyone, sticky, as /tmp is: tests run parts of themselves as
  // another user (nobody, a service's dynamic user) and judge its access.
  if (!dir || ::chmod(dir, 01777) != 0) {
    std::perror("covor tests: a temporary directory");
    return 1;
  }
  ::setenv("TMPDIR", dir, 1);
  ::setenv("COVOR_TEST_TMPDIR", dir, 1);
  const bool keep = std::getenv("COVOR_KEEP_TEST_TMP") != nullptr;
  if (keep) std::printf("temporary directory: %s (kept: COVOR_KEEP_TEST_TMP)\n", dir);
  const int rc = RUN_ALL_TESTS();
  if (!keep) {
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
  }
  return rc;
}
