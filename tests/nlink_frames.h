// Frames of real Nooploop LinkTrack modules, as Nooploop's own parser test
// holds them (NooploopStudio/nlink_parser, also published as
// nooploop-dev/nlink_parser, test/test_nlink_parser.cpp, BSD-3-Clause), for
// the decoder's tests and the fuzz corpus.
#pragma once

#include <string>

namespace covor::test {

// A NodeFrame2 frame of a real LinkTrack tag (id 1) ranging to anchors 0-3:
// 3.179, 5.548, 6.728 and 4.651 m, as Nooploop's parser test expects.
inline constexpr const char* kNooploopNodeFrame2 =
    "55 04 ac 00 02 01 ba 66 1d 00 06 09 ff de 0a 00 df ff ff e8 03 00 fa ff ff 1a 00 00 00 00 00 c0 12 00 00 00 "
    "00 00 00 00 27 ac e2 3c 56 ed 1c 3c d2 70 3b bd 32 57 66 3e 3b cb 1b 41 93 70 61 bd 25 b2 6b 41 a1 22 6c 41 "
    "da da 6b 41 6d 23 e9 23 70 dd db f7 30 3f 5f d6 31 3f ba 81 1e 3e 47 69 e2 bd 91 9b 40 40 c5 23 00 00 40 40 "
    "5c d5 1c 00 00 00 1d 00 6d 13 04 01 00 6b 0c 00 b1 9f a6 66 1d 00 16 45 01 01 ac 15 00 b4 a1 a6 66 1d 00 d3 "
    "01 01 02 48 1a 00 ca 9f a6 66 1d 00 38 ba 01 03 2b 12 00 c6 a0 a6 66 1d 00 64 40 25";

// A TagFrame0 frame (the anchor-based mode's tag) and a NodeFrame3 frame
// (distributed ranging, ranges only) of real modules, from the same test of
// Nooploop's, which expects the TagFrame0's distances to anchors 0-3 to be
// 3.125, 5.539, 6.861 and 4.684 m at system time 71627 ms, and the
// NodeFrame3's nodes 0-3 at 2.85, 6.051, 7.304 and 5.35 m with first-path
// power -90.5, -91, -85, -92 dBm and received -79.5, -80, -79.5, -80 dBm, at
// system time 7262319 ms.
inline constexpr const char* kNooploopTagFrame0 =
    "55 01 01 02 8e 0a 00 a5 ff ff e8 03 00 da ff ff fa ff ff 00 00 00 35 0c 00 a3 15 00 cd 1a 00 4c 12 00 00 00 "
    "00 00 00 00 00 00 00 00 00 00 27 ac e2 3c a2 7d 0b 3c d2 70 3b bd cf a5 80 3e 3e fc 1b 41 1f a1 26 bd 26 5d "
    "57 41 bd 80 57 41 3f 63 57 41 71 38 f5 25 44 fa 8a 22 28 bf 5a b7 00 be 20 4f 3d bf 1c 0b 52 3d f4 26 3d 40 "
    "0c ae 00 00 cb 17 01 00 f0 0b 10 ff 54 13 1d 48 00 00 bc fd";
inline constexpr const char* kNooploopNodeFrame3 =
    "55 05 32 00 02 01 f8 11 07 00 6f d0 6e 00 00 00 01 02 5a 13 04 01 00 22 0b 00 b5 9f 01 01 a3 17 00 b6 a0 01 "
    "02 88 1c 00 aa 9f 01 03 e6 14 00 b8 a0 9a";

/// Bytes from hex pairs, spaces between them ignored.
inline std::string fromHex(const char* hex) {
  std::string out;
  for (const char* p = hex; *p;) {
    if (*p == ' ') {
      ++p;
      continue;
    }
    out.push_back(static_cast<char>(std::stoi(std::string(p, 2), nullptr, 16)));
    p += 2;
  }
  return out;
}

}  // namespace covor::test
