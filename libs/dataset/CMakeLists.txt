# slamcast::dataset_core: frames, images, text layouts, synthetic scenes and
# trajectory metrics; no image codecs, so it builds where OpenCV is missing (the
# GPU machine). slamcast::dataset adds the readers and writers of image files.
slamcast_library(dataset_core
  SOURCES src/frame.cpp src/association.cpp src/trajectory.cpp src/layout.cpp
          src/synthetic_scene.cpp src/synthetic_sequence.cpp
  DEPS slamcast::core
  PRIVATE_DEPS Eigen3::Eigen)

if(SLAMCAST_HAVE_OPENCV)
  slamcast_library(dataset
    SOURCES src/image_io.cpp src/dataset.cpp src/tum_writer.cpp
    DEPS slamcast::dataset_core
    PRIVATE_DEPS ${OpenCV_LIBS})
  target_include_directories(slamcast_dataset SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
endif()
