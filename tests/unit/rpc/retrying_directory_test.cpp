#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <mutex>
#include <thread>
#include <vector>

#include "slamcast/core/error.h"
#include "slamcast/rpc/routing.h"
#include "test_support.h"

namespace slamcast::rpc {
namespace {

using namespace std::chrono_literals;

// Waits up to 5 s for `done`.
template <typename Predicate>
bool eventually(Predicate done) {
  const auto deadline = std::chrono::steady_clock::now() + 5s;
  while (!done()) {
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(5ms);
  }
  return true;
}

// What the hooks saw, in order.
struct Seen {
  std::mutex mutex;
  std::vector<std::string> events;
  void add(std::string event) {
    std::lock_guard lock(mutex);
    events.push_back(std::move(event));
  }
  std::vector<std::string> get() {
    std::lock_guard lock(mutex);
    return events;
  }
};

// `self`, once set, is the directory whose hooks these are.
RetryingDirectory::Hooks recording(Seen& seen, const std::atomic<RetryingDirectory*>* self = nullptr) {
  RetryingDirectory::Hooks hooks;
  hooks.is_final = [](const Error& e) { return e.code() == ErrorCode::kInvalidArgument; };
  hooks.unresolved = [&seen](const Error&) { seen.add("unresolved"); };
  hooks.retry_failed = [&seen](const Error&) { seen.add("retry_failed"); };
  hooks.resolved_late = [&seen](const BackendDirectory& d) {
    seen.add("resolved_late " + std::to_string(d.ring()->backends().size()));
  };
  hooks.prepare = [&seen, self](BackendDirectory&) {
    RetryingDirectory* const directory = self ? self->load() : nullptr;
    seen.add(directory && directory->current() ? "prepare after publishing" : "prepare");
  };
  hooks.adopted = [&seen] { seen.add("adopted"); };
  return hooks;
}

TEST(RetryingDirectory, ResolvableSpecIsAdoptedAtOnce) {
  Seen seen;
  const RetryingDirectory directory(parse_backend_spec("m2:50052,m1:50052"), 1s, recording(seen));
  ASSERT_NE(directory.current(), nullptr);
  EXPECT_EQ(directory.current()->ring()->backends(), (std::vector<std::string>{"m1:50052", "m2:50052"}));
  EXPECT_EQ(seen.get(), (std::vector<std::string>{"prepare", "adopted"}));
}

TEST(RetryingDirectory, KeepsTryingUntilTheFileListsReplicas) {
  const test::TempDir dir;
  const std::string path = dir.path() + "/replicas";
  Seen seen;
  std::atomic<RetryingDirectory*> self{nullptr};
  RetryingDirectory directory(parse_backend_spec("file:" + path), 20ms, recording(seen, &self));
  self = &directory;
  EXPECT_EQ(directory.current(), nullptr);
  ASSERT_TRUE(eventually([&] { return seen.get().size() >= 2; }));  // a retry failed meanwhile
  dir.replace("replicas", "m1:50052\nm3:50052\n");
  ASSERT_TRUE(eventually([&] { return directory.current() != nullptr; }));
  EXPECT_EQ(directory.current()->ring()->backends(), (std::vector<std::string>{"m1:50052", "m3:50052"}));
  ASSERT_TRUE(eventually([&] { return seen.get().back() == "adopted"; }));
  auto events = seen.get();
  EXPECT_EQ(events.front(), "unresolved");
  ASSERT_GE(events.size(), 5u);
  for (size_t i = 1; i + 3 < events.size(); ++i) EXPECT_EQ(events[i], "retry_failed");
  EXPECT_EQ(std::vector<std::string>(events.end() - 3, events.end()),
            (std::vector<std::string>{"resolved_late 2", "prepare", "adopted"}));

  // The adopted directory follows the file, and retrying has stopped.
  std::atomic<int> changes{0};
  directory.current()->on_change([&](const HashRing& ring) {
    if (ring.backends().size() == 1) ++changes;
  });
  dir.replace("replicas", "m3:50052\n");
  EXPECT_TRUE(eventually([&] { return changes.load() > 0; }));
  EXPECT_EQ(seen.get().size(), events.size());
}

TEST(RetryingDirectory, FinalErrorsAreRethrown) {
  const test::TempDir dir;
  Seen seen;
  const std::string bad = dir.write("bad", "m1:50052 m2\n");
  try {
    RetryingDirectory directory(parse_backend_spec("file:" + bad), 20ms, recording(seen));
    FAIL() << "a file that lists nonsense was retried";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
  }
  EXPECT_TRUE(seen.get().empty());

  // Without is_final every error is retried.
  RetryingDirectory::Hooks hooks;
  std::atomic<int> failures{0};
  hooks.retry_failed = [&](const Error& e) {
    if (e.code() == ErrorCode::kInvalidArgument) ++failures;
  };
  const RetryingDirectory retried(parse_backend_spec("file:" + bad), 1ms, std::move(hooks));
  EXPECT_EQ(retried.current(), nullptr);
  EXPECT_TRUE(eventually([&] { return failures.load() > 0; }));
}

TEST(RetryingDirectory, StopsRetryingWhenDestroyed) {
  const test::TempDir dir;
  std::atomic<int> failures{0};
  const auto start = std::chrono::steady_clock::now();
  {
    RetryingDirectory::Hooks hooks;
    hooks.retry_failed = [&](const Error&) { ++failures; };
    const RetryingDirectory directory(parse_backend_spec("file:" + dir.path() + "/missing"), 10s, std::move(hooks));
    EXPECT_EQ(directory.current(), nullptr);
  }
  EXPECT_LT(std::chrono::steady_clock::now() - start, 5s);  // did not wait out the retry interval
  EXPECT_EQ(failures.load(), 0);
}

}  // namespace
}  // namespace slamcast::rpc
