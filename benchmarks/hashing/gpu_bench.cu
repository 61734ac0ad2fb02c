// GPU benchmark of the hash set: insert, find hit, find miss, erase and
// extract of device-resident 64-bit random keys, for 2^20 / 2^24 / 2^26 slots,
// load factors 0.5 / 0.8 / 0.9, the bucket layout with lock-free insertion
// (the default) and with locked insertion (the previous default), and the
// paper's layout, all in one run. Each figure is the median of several runs
// timed with CUDA events after a warm-up run; allocation, copies and the
// refill between runs are outside the timed region. Prints a markdown table
// and writes it to $SLAMCAST_LOG_DIR/hashing_gpu_bench.md when set.
//
//   hashing_gpu_bench [--runs N] [--max-log2 26]

#include <cuda_runtime.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "slamcast/core/cuda/buffer.cuh"
#include "slamcast/core/cuda/check.cuh"
#include "slamcast/core/device.h"
#include "slamcast/core/hash.h"
#include "slamcast/hashing/hash_set.h"

namespace {

using namespace slamcast;
using namespace slamcast::hashing;

// Distinct keys: the mixer is a bijection; hits use indices [0, n), misses [2^40, 2^40 + n).
__global__ void make_keys(uint64_t* keys, size_t n, uint64_t first) {
  const size_t i = blockIdx.x * static_cast<size_t>(blockDim.x) + threadIdx.x;
  if (i < n) keys[i] = MixHash{}(first + i);
}

__global__ void count_status(const Status* status, size_t n, Status want, unsigned long long* count) {
  const size_t i = blockIdx.x * static_cast<size_t>(blockDim.x) + threadIdx.x;
  if (i < n && status[i] == want) atomicAdd(count, 1ull);
}

size_t count(const cuda::DeviceBuffer<Status>& status, size_t n, Status want) {
  cuda::DeviceBuffer<unsigned long long> c(1);
  c.fill_zero();
  count_status<<<cuda::grid_for(n, 256), 256>>>(status.data(), n, want, c.data());
  SLAMCAST_CUDA_CHECK_LAUNCH();
  return c.to_host()[0];
}

class Timer {
 public:
  Timer() {
    SLAMCAST_CUDA_CHECK(cudaEventCreate(&start_));
    SLAMCAST_CUDA_CHECK(cudaEventCreate(&stop_));
  }
  ~Timer() {
    cudaEventDestroy(start_);
    cudaEventDestroy(stop_);
  }
  void start() { SLAMCAST_CUDA_CHECK(cudaEventRecord(start_)); }
  double stop_ms() {
    SLAMCAST_CUDA_CHECK(cudaEventRecord(stop_));
    SLAMCAST_CUDA_CHECK(cudaEventSynchronize(stop_));
    float ms = 0;
    SLAMCAST_CUDA_CHECK(cudaEventElapsedTime(&ms, start_, stop_));
    return ms;
  }

 private:
  cudaEvent_t start_, stop_;
};

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

// What a row measures: a layout and, for kBuckets, an insertion mode.
struct Variant {
  const char* name;
  Layout layout;
  Insertion insertion;
};
constexpr Variant kVariants[] = {
    {"buckets", Layout::kBuckets, Insertion::kLockFree},
    {"buckets-locked", Layout::kBuckets, Insertion::kLocked},
    {"paper", Layout::kPaper, Insertion::kLocked},
};

struct Row {
  int log2_slots;
  double load;
  size_t keys;
  double insert, find_hit, find_miss, erase, extract, rebuild;  // G keys / s
  size_t not_inserted, not_found, false_hits;
};

Row measure(const Variant& variant, int log2_slots, double load, int runs) {
  const size_t slots = size_t{1} << log2_slots;
  TableOptions o;
  o.backend = Backend::kCuda;
  o.layout = variant.layout;
  o.insertion = variant.insertion;
  o.capacity = slots;
  o.grow = false;
  HashSet<uint64_t> set(o);
  const size_t n = static_cast<size_t>(load * static_cast<double>(set.capacity()));
  cuda::DeviceBuffer<uint64_t> keys(n), misses(n), out(n);
  cuda::DeviceBuffer<Status> status(n);
  make_keys<<<cuda::grid_for(n, 256), 256>>>(keys.data(), n, 0);
  make_keys<<<cuda::grid_for(n, 256), 256>>>(misses.data(), n, uint64_t{1} << 40);
  SLAMCAST_CUDA_CHECK_LAUNCH();
  SLAMCAST_CUDA_CHECK(cudaDeviceSynchronize());
  Timer timer;
  Row row{log2_slots, load, n, 0, 0, 0, 0, 0, 0, 0, 0, 0};
  auto rate = [&](const std::vector<double>& ms) { return static_cast<double>(n) / (median(ms) * 1e-3) / 1e9; };
  std::vector<double> t_insert, t_hit, t_miss, t_erase, t_extract, t_rebuild;
  for (int run = 0; run <= runs; ++run) {  // run 0 warms up
    set.clear();
    timer.start();
    set.insert_device(keys.data(), n, status.data());
    const double ins = timer.stop_ms();
    if (run == 0) row.not_inserted = n - count(status, n, Status::kInserted);
    timer.start();
    set.find_device(keys.data(), n, status.data());
    const double hit = timer.stop_ms();
    if (run == 0) row.not_found = n - count(status, n, Status::kFound);
    timer.start();
    set.find_device(misses.data(), n, status.data());
    const double miss = timer.stop_ms();
    if (run == 0) row.false_hits = count(status, n, Status::kFound);
    timer.start();
    set.erase_device(keys.data(), n, status.data());
    const double era = timer.stop_ms();
    // Lock-free insertion would find the erased slots taken (device calls do
    // not rebuild): extraction starts from a fresh table in every variant.
    set.clear();
    set.insert_device(keys.data(), n, status.data());
    SLAMCAST_CUDA_CHECK(cudaDeviceSynchronize());
    timer.start();
    const size_t got = set.extract_device(n, ExtractOrder::kArbitrary, out.data());
    const double ext = timer.stop_ms();
    if (got != n - row.not_inserted) {
      std::fprintf(stderr, "extract returned %zu of %zu keys\n", got, n - row.not_inserted);
      std::exit(1);
    }
    // A rebuild at the same size after the last eighth of the keys was erased
    // (what a lock-free table does once erased slots crowd it): host call,
    // allocation of the new storage included.
    set.clear();
    set.insert_device(keys.data(), n, status.data());
    set.erase_device(keys.data() + (n - n / 8), n / 8, status.data());
    SLAMCAST_CUDA_CHECK(cudaDeviceSynchronize());
    const auto t0 = std::chrono::steady_clock::now();
    set.rehash(set.capacity());
    const double reb = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    if (run == 0) continue;
    t_rebuild.push_back(reb);
    t_insert.push_back(ins);
    t_hit.push_back(hit);
    t_miss.push_back(miss);
    t_erase.push_back(era);
    t_extract.push_back(ext);
  }
  row.insert = rate(t_insert);
  row.find_hit = rate(t_hit);
  row.find_miss = rate(t_miss);
  row.erase = rate(t_erase);
  row.extract = rate(t_extract);
  row.rebuild = static_cast<double>(n - n / 8) / (median(t_rebuild) * 1e-3) / 1e9;
  return row;
}

}  // namespace

int main(int argc, char** argv) {
  int runs = 7, max_log2 = 26;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "--runs") runs = std::atoi(argv[i + 1]);
    if (a == "--max-log2") max_log2 = std::atoi(argv[i + 1]);
  }
  if (!cuda_available()) {
    std::fprintf(stderr, "hashing_gpu_bench: no CUDA device\n");
    return 1;
  }
  std::ostringstream md;
  md << "GPU: " << cuda_device_name(0) << ", 64-bit random keys, median of " << runs
     << " runs (CUDA events), G keys/s; rebuild: same-size rehash after erasing 1/8 of the keys (host clock,"
     << " allocation included), keys moved per s\n\n"
     << "| layout | slots | load | keys | insert | find hit | find miss | erase | extract | rebuild | kFull | lost | false hits |\n"
     << "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
  std::printf("%s", md.str().c_str());
  for (int log2 : {20, 24, 26}) {
    if (log2 > max_log2) continue;
    for (double load : {0.5, 0.8, 0.9}) {
      for (const Variant& variant : kVariants) {
        const Row r = measure(variant, log2, load, runs);
        char line[512];
        std::snprintf(line, sizeof line,
                      "| %s | 2^%d | %.1f | %zu | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f | %zu | %zu | %zu |\n",
                      variant.name, log2, load, r.keys, r.insert, r.find_hit, r.find_miss,
                      r.erase, r.extract, r.rebuild, r.not_inserted, r.not_found - r.not_inserted, r.false_hits);
        std::printf("%s", line);
        std::fflush(stdout);
        md << line;
      }
    }
  }
  if (const char* dir = std::getenv("SLAMCAST_LOG_DIR")) {
    std::ofstream(std::string(dir) + "/hashing_gpu_bench.md") << md.str();
  }
  return 0;
}
