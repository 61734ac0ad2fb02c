# Deployment files, checked without a Docker engine or a cluster (see docs/deploy.md).
find_package(Python3 REQUIRED COMPONENTS Interpreter)
add_test(NAME deploy_config_check
         COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/check-deploy.py)
set_tests_properties(deploy_config_check PROPERTIES LABELS unit TIMEOUT 120)
