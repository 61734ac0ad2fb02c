# Deployment files, checked without a Docker engine or a cluster (see docs/deploy.md).
find_package(Python3 REQUIRED COMPONENTS Interpreter)
add_test(NAME deploy_config_check
         COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/check-deploy.py)
set_tests_properties(deploy_config_check PROPERTIES LABELS unit TIMEOUT 120)

# Every flag, environment variable and port the deployment files give a binary is in its --help.
# Registered once all binaries the files name are part of the build.
set(deploy_binaries slamcast-gateway slamcast-model-server slamcast-reconstruction slamcast-healthcheck)
set(have_deploy_binaries TRUE)
foreach(binary IN LISTS deploy_binaries)
  if(NOT TARGET ${binary})
    set(have_deploy_binaries FALSE)
  endif()
endforeach()
if(have_deploy_binaries)
  add_test(NAME deploy_flags_check
           COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/check-deploy.py
                   --bin-dir $<TARGET_FILE_DIR:slamcast-gateway>)
  set_tests_properties(deploy_flags_check PROPERTIES LABELS unit TIMEOUT 120)
else()
  message(STATUS "deploy_flags_check not registered: it needs the targets ${deploy_binaries}")
endif()
