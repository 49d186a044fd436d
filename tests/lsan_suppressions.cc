// Built into the tests of sanitizer builds (-DCOVOR_SANITIZE). LeakSanitizer:
// leaks of third-party libraries that OpenCV's video I/O loads when it probes
// for cameras (libusb, libdc1394, libgphoto2). They are not CoVOR's.
extern "C" const char* __lsan_default_suppressions() {
  return "leak:libusb\nleak:libdc1394\nleak:libgphoto2\n";
}

// ThreadSanitizer (-DCOVOR_SANITIZE=thread): reports inside libraries built
// without it, which synchronise in ways it cannot see. They are Cyclone DDS's
// receive buffers and serialiser caches (ddsrt atomics), and GDAL's mutexes,
// which OpenCV's image I/O loads. A report with a Cyclone frame is dropped
// even if CoVOR's code is on the other side. Each DDS entity is used by one
// thread only (the swarm's by the network thread, the pose output's by the
// pose thread: docs/architecture.md), which is what keeps that side safe.
extern "C" const char* __tsan_default_suppressions() {
  return "race:libddsc.so\ndeadlock:libgdal.so\n";
}
