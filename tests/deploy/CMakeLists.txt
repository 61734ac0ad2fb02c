# Deployment files, checked without a Docker engine or a cluster (see docs/deploy.md).
find_package(Python3 REQUIRED COMPONENTS Interpreter)
add_test(NAME deploy_config_check
         COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/check-deploy.py)
set_tests_properties(deploy_config_check PROPERTIES LABELS unit TIMEOUT 180)

# The flags the compose files, the Dockerfile and the chart's renderings set are flags of the
# binaries they go to, and the services start and answer their probes with exactly those
# settings (internal mutual TLS included).
add_test(NAME deploy_flags_check
         COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/check-deploy.py
                 --bin-dir $<TARGET_FILE_DIR:slamcast-gateway> --run)
set_tests_properties(deploy_flags_check PROPERTIES LABELS unit TIMEOUT 300)
