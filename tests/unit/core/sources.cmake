list(APPEND PHONEMENET_TEST_SOURCES
  unit/core/test_config.cpp
  unit/core/test_core.cpp
  unit/core/test_helpers.cpp
  unit/core/test_output.cpp
  unit/core/test_checked.cpp)
