slamcast_test(client_tests
  SOURCES model_store_test.cpp rate_control_test.cpp render_test.cpp
  DEPS slamcast::client
  LABELS unit)
