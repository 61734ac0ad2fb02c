#pragma once
// ThreadSanitizer annotations for the orderings that gRPC guarantees but establishes inside its
// uninstrumented libraries (absl::Mutex futexes, atomics of gRPC core), where TSAN cannot see
// them: "a reaction runs after the operation that caused it was started", "OnDone runs after
// every other reaction returned", "gRPC drops an object it was handed after its last call".
// SLAMCAST_HAPPENS_BEFORE(key) goes right before the hand-off to gRPC, SLAMCAST_HAPPENS_AFTER(key)
// first thing where gRPC hands control back; keys are addresses. Empty unless built with
// -fsanitize=thread. See DEVELOPERS.md (ThreadSanitizer).
//
// The orderings annotated: a stream's operations and its reactions (rpc/stream.h), a server's
// start and the handlers of its calls, those calls and the end of the server's drain
// (rpc/server.h: HandlerScope), objects handed to gRPC and their destruction (an
// AuthMetadataProcessor), a unary call and its OnDone.
//
// GrpcCode marks the calls our code makes into gRPC's call machinery (StartRead, StartWrite,
// Finish, binding a call...): what gRPC's header code does in them on our thread (fill its
// operation batches, serialise the message) is then not checked, like the rest of gRPC, since
// gRPC orders it with its own threads in ways TSAN cannot see. new_for_grpc() allocates an
// object that gRPC fills and uses on its threads (a ClientContext) the same way. OurCode, in
// every reaction, checks our code again should gRPC ever call it from inside such a call.

#if defined(__SANITIZE_THREAD__)
#define SLAMCAST_TSAN 1
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer)
#define SLAMCAST_TSAN 1
#endif
#endif

#include <memory>
#include <utility>

#if defined(SLAMCAST_TSAN)
#include <sanitizer/tsan_interface.h>
extern "C" void __tsan_ignore_thread_begin(void);
extern "C" void __tsan_ignore_thread_end(void);
#define SLAMCAST_HAPPENS_BEFORE(key) __tsan_release(const_cast<void*>(static_cast<const volatile void*>(key)))
#define SLAMCAST_HAPPENS_AFTER(key) __tsan_acquire(const_cast<void*>(static_cast<const volatile void*>(key)))
#else
#define SLAMCAST_HAPPENS_BEFORE(key) ((void)0)
#define SLAMCAST_HAPPENS_AFTER(key) ((void)0)
#endif

namespace slamcast::rpc {
namespace detail {
// ServerRunner::start() happens before the handlers of the calls it then receives; every call
// (its handler and its reactor's OnDone) happens before ServerRunner's drain returns.
inline char server_started_key;
inline char calls_done_key;
#if defined(SLAMCAST_TSAN)
inline thread_local int grpc_code_depth = 0;
#endif
}  // namespace detail

class GrpcCode {
 public:
#if defined(SLAMCAST_TSAN)
  GrpcCode() {
    if (detail::grpc_code_depth++ == 0) __tsan_ignore_thread_begin();
  }
  ~GrpcCode() {
    if (--detail::grpc_code_depth == 0) __tsan_ignore_thread_end();
  }
#else
  GrpcCode() {}
#endif
  GrpcCode(const GrpcCode&) = delete;
  GrpcCode& operator=(const GrpcCode&) = delete;
};

class OurCode {
 public:
#if defined(SLAMCAST_TSAN)
  OurCode() : depth_(detail::grpc_code_depth) {
    if (depth_ == 0) return;
    detail::grpc_code_depth = 0;
    __tsan_ignore_thread_end();
  }
  ~OurCode() {
    if (depth_ == 0) return;
    __tsan_ignore_thread_begin();
    detail::grpc_code_depth = depth_;
  }

 private:
  int depth_;
#else
  OurCode() {}
#endif

 public:
  OurCode(const OurCode&) = delete;
  OurCode& operator=(const OurCode&) = delete;
};

template <class T, class... Args>
std::unique_ptr<T> new_for_grpc(Args&&... args) {
  const GrpcCode unseen;
  return std::make_unique<T>(std::forward<Args>(args)...);
}

}  // namespace slamcast::rpc
