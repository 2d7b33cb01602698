list(APPEND PHONEMENET_TEST_SOURCES unit/formats/test_tensor_io.cpp unit/formats/test_mesh_wav.cpp)
list(APPEND PHONEMENET_TEST_SOURCES unit/formats/test_livelink.cpp)
