# Marching-Cubes conversion, meshing, LoD and export. Needs only core: it is built on the GPU
# machine and by clients, so no OpenCV or gRPC here.
slamcast_library(mc
  SOURCES src/tables.cpp src/convert.cpp src/mesh.cpp src/lod.cpp src/mesh_blocks.cpp src/export.cpp
          src/sdf_sampler.cpp
  DEPS slamcast::core)
