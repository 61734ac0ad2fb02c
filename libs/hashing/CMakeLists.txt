slamcast_library(hashing
  SOURCES src/tables.cpp src/cpu/cpu_table.cpp
  DEPS slamcast::core)
