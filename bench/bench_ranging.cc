// Decoder throughput: lines (or frames) per second for the serial protocols and CSV rows.
#include <benchmark/benchmark.h>

#include "covor/ranging/line_protocols.h"
#include "covor/ranging/linktrack.h"
#include "covor/ranging/range_source.h"

using namespace covor::ranging;

namespace {
std::string block(const std::string& line, int n) {
  std::string s;
  for (int i = 0; i < n; ++i) s += line;
  return s;
}

void runDecoder(benchmark::State& state, LineDecoder& d, const std::string& bytes, int lines) {
  LineSplitter split;
  DecodeStats st;
  std::vector<std::string> ls;
  std::vector<RangeSample> out;
  for (auto _ : state) {
    ls.clear();
    out.clear();
    split.process(bytes, ls, st);
    for (const auto& l : ls) d.process(l, 1.0, out, st);
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(state.iterations() * lines);
  state.counters["lines_per_s"] = benchmark::Counter(static_cast<double>(state.iterations() * lines),
                                                     benchmark::Counter::kIsRate);
}

void BM_Dwm1001Lec(benchmark::State& state) {
  Dwm1001Decoder d({1, 200, 0.1, 10});
  const std::string line =
      "DIST,4,AN0,022E,7.94,8.03,0.00,3.44,AN1,9280,7.95,0.00,0.00,5.68,AN2,DCAE,0.00,8.03,0.00,7.76,"
      "AN3,5431,0.00,0.00,0.00,8.73,POS,6.95,5.37,-1.97,52\r\n";
  runDecoder(state, d, block(line, 1000), 1000);
}
BENCHMARK(BM_Dwm1001Lec);

void BM_CovorLine(benchmark::State& state) {
  CovorLineDecoder d({1, 200, 0.1, 10});
  std::string bytes;
  for (int i = 0; i < 1000; ++i) bytes += formatCovorLine(1000.0 + i, i % 2, 3, 12.3 + 0.001 * i, -80, -81);
  runDecoder(state, d, bytes, 1000);
}
BENCHMARK(BM_CovorLine);

// LinkTrack NodeFrame2 frames of 4 nodes (a tag ranging to 4 anchors), read
// 256 bytes at a time as a serial port gives them.
void BM_LinkTrackNodeFrame2(benchmark::State& state) {
  std::string bytes;
  for (std::uint32_t i = 0; i < 1000; ++i) {
    std::vector<LinkTrackNode> nodes;
    for (std::uint8_t a = 0; a < 4; ++a) nodes.push_back({1, a, 3.0 + a + 0.001 * i, -88, -80, 1000 * i});
    bytes += encodeLinkTrackFrame(1, 1000 * i + 20, nodes);
  }
  DecodeStats st;
  std::vector<RangeSample> out;
  for (auto _ : state) {
    LinkTrackDecoder d({1, 200, 0.1, 10});
    out.clear();
    for (std::size_t at = 0; at < bytes.size(); at += 256)
      d.process(std::string_view(bytes).substr(at, 256), 1.0e6 + 1e-3 * static_cast<double>(at), out, st);
    benchmark::DoNotOptimize(out.data());
  }
  state.counters["frames_per_s"] = benchmark::Counter(static_cast<double>(state.iterations() * 1000),
                                                      benchmark::Counter::kIsRate);
  state.counters["MB_per_s"] = benchmark::Counter(static_cast<double>(state.iterations() * bytes.size()) / 1e6,
                                                  benchmark::Counter::kIsRate);
}
BENCHMARK(BM_LinkTrackNodeFrame2);

void BM_CsvRow(benchmark::State& state) {
  const std::string row = "12.345678,1,anchor,3,10.2500,0.1000,-80.00,-82.50";
  RangeSample s;
  for (auto _ : state) benchmark::DoNotOptimize(parseCsvRow(row, &s));
  state.counters["lines_per_s"] = benchmark::Counter(static_cast<double>(state.iterations()),
                                                     benchmark::Counter::kIsRate);
}
BENCHMARK(BM_CsvRow);
}  // namespace

BENCHMARK_MAIN();
