// The GPU placement policy: least-loaded by sessions, then by reserved memory, then by index;
// deterministic; never over a device's memory.

#include <gtest/gtest.h>

#include "slamcast/core/error.h"
#include "slamcast/reconstruction/placement.h"

namespace slamcast::reconstruction {
namespace {

constexpr uint64_t GiB = uint64_t{1} << 30;

TEST(GpuPlacement, NoDevicesPlacesNothing) {
  GpuPlacement placement;
  EXPECT_FALSE(placement.place(1));
}

TEST(GpuPlacement, SpreadsSessionsRoundRobinOverEqualDevices) {
  GpuPlacement placement({{0, 80 * GiB}, {1, 80 * GiB}, {2, 80 * GiB}, {3, 80 * GiB}});
  std::vector<int> order;
  for (int i = 0; i < 8; ++i) order.push_back(*placement.place(GiB));
  EXPECT_EQ(order, (std::vector<int>{0, 1, 2, 3, 0, 1, 2, 3}));
  for (int d = 0; d < 4; ++d) {
    EXPECT_EQ(placement.sessions(d), 2);
    EXPECT_EQ(placement.reserved_bytes(d), 2 * GiB);
  }
}

TEST(GpuPlacement, FewestSessionsFirstThenLeastMemory) {
  GpuPlacement placement({{0, 80 * GiB}, {1, 80 * GiB}});
  EXPECT_EQ(placement.place(10 * GiB), 0);
  EXPECT_EQ(placement.place(1 * GiB), 1);
  // Both hold one session; device 1 has less reserved.
  EXPECT_EQ(placement.place(1 * GiB), 1);
  // Device 0 has fewer sessions now, though more memory in use.
  EXPECT_EQ(placement.place(1 * GiB), 0);
}

TEST(GpuPlacement, ReleasedCapacityIsUsedAgain) {
  GpuPlacement placement({{0, 80 * GiB}, {1, 80 * GiB}});
  EXPECT_EQ(placement.place(GiB), 0);
  EXPECT_EQ(placement.place(GiB), 1);
  EXPECT_EQ(placement.place(GiB), 0);
  placement.release(0, GiB);
  placement.release(0, GiB);
  EXPECT_EQ(placement.sessions(0), 0);
  EXPECT_EQ(placement.place(GiB), 0);
  EXPECT_EQ(placement.place(GiB), 0) << "1 session on device 0 and 1: lower reserved memory (equal), lower index";
}

TEST(GpuPlacement, NeverOverADevicesMemory) {
  GpuPlacement placement({{0, 3 * GiB}, {1, 2 * GiB}});
  EXPECT_EQ(placement.place(2 * GiB), 0);
  EXPECT_EQ(placement.place(2 * GiB), 1);
  EXPECT_FALSE(placement.place(2 * GiB)) << "1 GiB left on device 0, none on device 1";
  EXPECT_EQ(placement.place(GiB), 0);
  EXPECT_FALSE(placement.place(1));
  placement.release(1, 2 * GiB);
  EXPECT_EQ(placement.place(2 * GiB), 1);
}

TEST(GpuPlacement, SkipsFullDevicesEvenWithFewerSessions) {
  // Device 1 is small: it takes one big session, later ones go to device 0.
  GpuPlacement placement({{0, 64 * GiB}, {1, 8 * GiB}});
  EXPECT_EQ(placement.place(6 * GiB), 0);
  EXPECT_EQ(placement.place(6 * GiB), 1);
  EXPECT_EQ(placement.place(6 * GiB), 0);
  EXPECT_EQ(placement.place(6 * GiB), 0);
  EXPECT_EQ(placement.sessions(0), 3);
  EXPECT_EQ(placement.sessions(1), 1);
}

TEST(GpuPlacement, DeterministicForTheSameSequence) {
  auto run = [] {
    GpuPlacement placement({{3, 40 * GiB}, {1, 40 * GiB}, {2, 20 * GiB}});
    std::vector<int> out;
    for (int i = 0; i < 20; ++i) {
      const uint64_t size = (i % 3 + 1) * GiB;
      if (auto d = placement.place(size)) {
        out.push_back(*d);
        if (i % 4 == 3) placement.release(*d, size);
      } else {
        out.push_back(-1);
      }
    }
    return out;
  };
  const auto first = run();
  EXPECT_EQ(first, run());
  EXPECT_EQ(first[0], 1) << "lowest index among equals, whatever the order given";
}

TEST(GpuPlacement, BadUse) {
  EXPECT_THROW(GpuPlacement({{0, GiB}, {0, GiB}}), Error);
  GpuPlacement placement({{0, GiB}});
  EXPECT_THROW(placement.release(0, 1), Error);
  EXPECT_THROW(placement.release(5, 1), Error);
}

TEST(GpuPlacement, BackendLabels) {
  EXPECT_EQ(backend_label(std::nullopt), "cpu");
  EXPECT_EQ(backend_label(2), "cuda:2");
}

}  // namespace
}  // namespace slamcast::reconstruction
