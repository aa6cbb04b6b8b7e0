// LeRobot export benchmark, the Parquet side: reads an exported dataset's data file, then
// writes the same table again REPEATS times with the export's writer (Snappy, 65,536-row
// groups), without and with the fsync of a durable commit, and prints the median time,
// frames/s and MB/s (of the file written). tests/bench/lerobot_export_bench.sh runs it beside
// pyarrow's write_table of the same table.
//
// usage: giftprep-lerobot-export-bench DATASET [REPEATS (default 5)]
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "stages/lerobot_export/parquet_table.h"

namespace fs = std::filesystem;
using giftprep::lerobot_export::ReadParquet;
using giftprep::lerobot_export::Table;
using giftprep::lerobot_export::WriteParquet;

namespace {

// Median seconds of `repeats` writes of `table` to `out`; the file's size into `bytes`.
double MedianWrite(const Table& table, const fs::path& out, bool durable, int repeats,
                   double& bytes) {
  std::vector<double> seconds;
  for (int i = 0; i < repeats; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    if (auto s = WriteParquet(table, out, {.durable = durable}); !s.ok()) {
      std::fprintf(stderr, "%s\n", s.message().c_str());
      std::exit(1);
    }
    seconds.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  bytes = static_cast<double>(fs::file_size(out));
  fs::remove(out);
  std::sort(seconds.begin(), seconds.end());
  return seconds[seconds.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s DATASET [REPEATS]\n", argv[0]);
    return 2;
  }
  const fs::path data = fs::path(argv[1]) / "data/chunk-000/file-000.parquet";
  const int repeats = argc > 2 ? std::max(1, std::atoi(argv[2])) : 5;
  auto table = ReadParquet(data);
  if (!table.ok()) {
    std::fprintf(stderr, "%s\n", table.status().message().c_str());
    return 1;
  }
  const fs::path out = fs::temp_directory_path() / ("lerobot-bench-" + std::to_string(::getpid()));
  const auto rows = static_cast<double>(table->RowCount());
  for (const bool durable : {false, true}) {
    double bytes = 0;
    const double median = MedianWrite(*table, out, durable, repeats, bytes);
    std::printf(
        "giftprep WriteParquet%s: %.0f frames, %zu columns, %.2f MB: median %.1f ms over "
        "%d, %.0f frames/s, %.1f MB/s\n",
        durable ? " + fsync" : "        ", rows, table->columns.size(), bytes / 1e6, median * 1e3,
        repeats, rows / median, bytes / 1e6 / median);
  }
  return 0;
}
