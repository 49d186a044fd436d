// Built into the tests of sanitizer builds (-DCOVOR_SANITIZE): leaks of
// third-party libraries that OpenCV's video I/O loads when it probes for
// cameras (libusb, libdc1394, libgphoto2). They are not CoVOR's.
extern "C" const char* __lsan_default_suppressions() {
  return "leak:libusb\nleak:libdc1394\nleak:libgphoto2\n";
}
