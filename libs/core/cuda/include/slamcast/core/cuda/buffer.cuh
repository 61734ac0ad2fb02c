#pragma once
// Owning device allocations and streams (RAII around cudaMalloc / cudaStream).

#include <cuda_runtime.h>

#include <cstddef>
#include <utility>
#include <vector>

#include "slamcast/core/cuda/check.cuh"

namespace slamcast::cuda {

template <class T>
class DeviceBuffer {
 public:
  DeviceBuffer() = default;
  explicit DeviceBuffer(size_t count) { resize(count); }
  ~DeviceBuffer() { release(); }
  DeviceBuffer(DeviceBuffer&& o) noexcept : ptr_(std::exchange(o.ptr_, nullptr)), size_(std::exchange(o.size_, 0)) {}
  DeviceBuffer& operator=(DeviceBuffer&& o) noexcept {
    if (this != &o) {
      release();
      ptr_ = std::exchange(o.ptr_, nullptr);
      size_ = std::exchange(o.size_, 0);
    }
    return *this;
  }
  DeviceBuffer(const DeviceBuffer&) = delete;
  DeviceBuffer& operator=(const DeviceBuffer&) = delete;

  // Discards the contents when the size changes.
  void resize(size_t count) {
    if (count == size_) return;
    release();
    if (count > 0) SLAMCAST_CUDA_CHECK(cudaMalloc(&ptr_, count * sizeof(T)));
    size_ = count;
  }
  void fill_zero(cudaStream_t stream = nullptr) {
    if (size_ > 0) SLAMCAST_CUDA_CHECK(cudaMemsetAsync(ptr_, 0, size_ * sizeof(T), stream));
  }
  void upload(const T* host, size_t count, cudaStream_t stream = nullptr) {
    if (count > size_) resize(count);
    if (count > 0) SLAMCAST_CUDA_CHECK(cudaMemcpyAsync(ptr_, host, count * sizeof(T), cudaMemcpyHostToDevice, stream));
  }
  void upload(const std::vector<T>& host, cudaStream_t stream = nullptr) { upload(host.data(), host.size(), stream); }
  void download(T* host, size_t count, cudaStream_t stream = nullptr) const {
    if (count > 0) SLAMCAST_CUDA_CHECK(cudaMemcpyAsync(host, ptr_, count * sizeof(T), cudaMemcpyDeviceToHost, stream));
  }
  std::vector<T> to_host(cudaStream_t stream = nullptr) const {
    std::vector<T> out(size_);
    download(out.data(), size_, stream);
    SLAMCAST_CUDA_CHECK(cudaStreamSynchronize(stream));
    return out;
  }

  T* data() { return ptr_; }
  const T* data() const { return ptr_; }
  size_t size() const { return size_; }
  size_t bytes() const { return size_ * sizeof(T); }

 private:
  void release() {
    if (ptr_) cudaFree(ptr_);
    ptr_ = nullptr;
    size_ = 0;
  }
  T* ptr_ = nullptr;
  size_t size_ = 0;
};

class Stream {
 public:
  Stream() { SLAMCAST_CUDA_CHECK(cudaStreamCreateWithFlags(&stream_, cudaStreamNonBlocking)); }
  ~Stream() {
    if (stream_) cudaStreamDestroy(stream_);
  }
  Stream(const Stream&) = delete;
  Stream& operator=(const Stream&) = delete;
  cudaStream_t get() const { return stream_; }
  operator cudaStream_t() const { return stream_; }
  void synchronize() const { SLAMCAST_CUDA_CHECK(cudaStreamSynchronize(stream_)); }

 private:
  cudaStream_t stream_ = nullptr;
};

// Grid size for a 1-D launch over n items.
inline unsigned grid_for(size_t n, unsigned block) { return static_cast<unsigned>((n + block - 1) / block); }

}  // namespace slamcast::cuda
