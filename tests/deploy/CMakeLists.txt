# Deployment files, checked without a Docker engine or a cluster (see docs/deploy.md).
find_package(Python3 REQUIRED COMPONENTS Interpreter)
add_test(NAME deploy_config_check
         COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/check-deploy.py)
set_tests_properties(deploy_config_check PROPERTIES LABELS unit TIMEOUT 180)

# The flags the compose files, the Dockerfile and the chart's renderings set are flags of the
# binaries they go to, the services start and answer their probes with exactly those settings
# (internal mutual TLS included), and a capture through the gateway reaches a viewer.
set(deploy_binaries slamcast-gateway slamcast-model-server slamcast-reconstruction slamcast-healthcheck
    slamcast-token slamcast-capture slamcast-explore)
set(deploy_binaries_built TRUE)
foreach(binary IN LISTS deploy_binaries)
  if(NOT TARGET ${binary})
    set(deploy_binaries_built FALSE)
  endif()
endforeach()
if(deploy_binaries_built)
  add_test(NAME deploy_flags_check
           COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/check-deploy.py
                   --bin-dir $<TARGET_FILE_DIR:slamcast-gateway> --run)
  set_tests_properties(deploy_flags_check PROPERTIES LABELS unit TIMEOUT 300)
endif()
