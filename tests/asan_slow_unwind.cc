// Built into test_vo and test_input_check in sanitizer builds: libgphoto2 (loaded by OpenCV's
// camera probing) allocates through a plugin that is unloaded before the leak
// check, and only the slow unwinder records the frames that name it for
// lsan_suppressions.cc.
extern "C" const char* __asan_default_options() { return "fast_unwind_on_malloc=0"; }
