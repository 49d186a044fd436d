// Decoder throughput: lines per second for the serial protocols and CSV rows.
#include <benchmark/benchmark.h>

#include "covor/ranging/line_protocols.h"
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
