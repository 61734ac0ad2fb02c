#pragma once
// Marks functions that run on both the host and a CUDA device. Headers that use
// it still compile with a plain C++ compiler: without nvcc the macro is empty.

#if defined(__CUDACC__)
#define SLAMCAST_HD __host__ __device__
#define SLAMCAST_DEVICE __device__
#define SLAMCAST_FORCEINLINE __forceinline__
#else
#define SLAMCAST_HD
#define SLAMCAST_DEVICE
#define SLAMCAST_FORCEINLINE inline __attribute__((always_inline))
#endif

// True while compiling device code (the device pass of nvcc).
#if defined(__CUDA_ARCH__)
#define SLAMCAST_DEVICE_PASS 1
#else
#define SLAMCAST_DEVICE_PASS 0
#endif

// For code with many call sites whose copies would overflow the GPU's
// instruction cache: a function that kernels call rather than inline, and a
// loop that device code keeps rolled. Host code inlines and unrolls as usual.
#if SLAMCAST_DEVICE_PASS
#define SLAMCAST_DEVICE_NOINLINE __noinline__
#define SLAMCAST_DEVICE_NO_UNROLL _Pragma("unroll 1")
#else
#define SLAMCAST_DEVICE_NOINLINE inline
#define SLAMCAST_DEVICE_NO_UNROLL
#endif
