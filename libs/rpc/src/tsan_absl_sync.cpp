// ThreadSanitizer builds only (SLAMCAST_SANITIZER=thread; see libs/rpc/CMakeLists.txt).
//
// gRPC synchronises its threads with absl::Mutex and absl::CondVar, and Debian's Abseil is not
// instrumented, so TSAN sees none of it: a closure that gRPC's executor hands from one thread to
// another, or a reaction that runs after another one ended, looks like a race. These definitions
// take the place of Abseil's for the calls that libgrpc, libgrpc++ and libgpr make (the
// executable's definition wins the dynamic symbol lookup), call Abseil's own, and tell TSAN what
// they did: a lock acquires what the last unlock of the same mutex released. They add no
// synchronisation of their own, only make the existing one visible.

#include <absl/base/config.h>
#include <absl/synchronization/mutex.h>
#include <absl/time/time.h>
#include <dlfcn.h>
#include <sanitizer/tsan_interface.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

// Referenced by a linker option of slamcast_rpc, so that every executable linking it gets this file.
extern "C" const char slamcast_tsan_absl_sync = 0;

namespace {

#define SLAMCAST_STRINGIFY_(x) #x
#define SLAMCAST_STRINGIFY(x) SLAMCAST_STRINGIFY_(x)

// Abseil's definition of `name` (a mangled name below the absl namespace, e.g. "5Mutex4LockEv").
template <class Fn>
Fn real(const char* name) {
#if ABSL_OPTION_USE_INLINE_NAMESPACE
  const std::string ns = SLAMCAST_STRINGIFY(ABSL_OPTION_INLINE_NAMESPACE_NAME);
  const std::string mangled = "_ZN4absl" + std::to_string(ns.size()) + ns + name;
#else
  const std::string mangled = std::string("_ZN4absl") + name;
#endif
  void* fn = dlsym(RTLD_NEXT, mangled.c_str());
  if (fn == nullptr) {
    std::fprintf(stderr, "tsan_absl_sync: Abseil has no %s\n", mangled.c_str());
    std::abort();
  }
  Fn typed;
  static_assert(sizeof(typed) == sizeof(fn));
  std::memcpy(&typed, &fn, sizeof(typed));
  return typed;
}

void acquired(const void* mu) { __tsan_acquire(const_cast<void*>(mu)); }
void releasing(const void* mu) { __tsan_release(const_cast<void*>(mu)); }

}  // namespace

namespace absl {
ABSL_NAMESPACE_BEGIN

void Mutex::Lock() {
  static const auto lock = real<void (*)(Mutex*)>("5Mutex4LockEv");
  lock(this);
  acquired(this);
}

bool Mutex::TryLock() {
  static const auto try_lock = real<bool (*)(Mutex*)>("5Mutex7TryLockEv");
  const bool locked = try_lock(this);
  if (locked) acquired(this);
  return locked;
}

void Mutex::Unlock() {
  static const auto unlock = real<void (*)(Mutex*)>("5Mutex6UnlockEv");
  releasing(this);
  unlock(this);
}

void ReleasableMutexLock::Release() {
  static const auto release = real<void (*)(ReleasableMutexLock*)>("19ReleasableMutexLock7ReleaseEv");
  static_assert(sizeof(ReleasableMutexLock) == sizeof(Mutex*), "ReleasableMutexLock holds only its mutex");
  releasing(*reinterpret_cast<Mutex* const*>(this));
  release(this);
}

// A wait unlocks and relocks `mu` inside Abseil.
void CondVar::Wait(Mutex* mu) {
  static const auto wait = real<void (*)(CondVar*, Mutex*)>("7CondVar4WaitEPNS0_5MutexE");
  releasing(mu);
  wait(this, mu);
  acquired(mu);
}

bool CondVar::WaitWithTimeout(Mutex* mu, Duration timeout) {
  static const auto wait =
      real<bool (*)(CondVar*, Mutex*, Duration)>("7CondVar15WaitWithTimeoutEPNS0_5MutexENS0_8DurationE");
  releasing(mu);
  const bool timed_out = wait(this, mu, timeout);
  acquired(mu);
  return timed_out;
}

bool CondVar::WaitWithDeadline(Mutex* mu, Time deadline) {
  static const auto wait = real<bool (*)(CondVar*, Mutex*, Time)>("7CondVar16WaitWithDeadlineEPNS0_5MutexENS0_4TimeE");
  releasing(mu);
  const bool timed_out = wait(this, mu, deadline);
  acquired(mu);
  return timed_out;
}

ABSL_NAMESPACE_END
}  // namespace absl
