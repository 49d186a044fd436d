// For a test binary that interposes Cyclone's dds_write (its own definition
// wins over libddsc's, for the covor libraries linked into it): the real one.
#pragma once

#include <dds/dds.h>
#include <dlfcn.h>

#include <cstring>

namespace covor::test {

/// libddsc's dds_write, found once (nullptr if it cannot be).
inline dds_return_t (*realDdsWrite())(dds_entity_t, const void*) {
  using Write = dds_return_t (*)(dds_entity_t, const void*);
  static const Write real = [] {
    Write f = nullptr;
    void* sym = dlsym(RTLD_NEXT, "dds_write");
    std::memcpy(&f, &sym, sizeof f);  // POSIX: a function's address from dlsym
    return f;
  }();
  return real;
}

/// Whether `writer` writes the topic named `topic`.
inline bool writerTopicIs(dds_entity_t writer, const char* topic) {
  char name[128] = {0};
  return dds_get_name(dds_get_topic(writer), name, sizeof name) > 0 && std::strcmp(name, topic) == 0;
}

}  // namespace covor::test
