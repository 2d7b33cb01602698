# Synthetic corpus generator tests (owner: synth).
list(APPEND PHONEMENET_TEST_SOURCES unit/datasets/test_synthetic.cpp unit/datasets/test_synthetic_lips.cpp)
