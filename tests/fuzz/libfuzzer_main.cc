// libFuzzer entry point; COVOR_FUZZ_TARGET names the target (fuzz_targets.h).
#include "fuzz_targets.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  covor::fuzz::COVOR_FUZZ_TARGET(data, size);
  return 0;
}
