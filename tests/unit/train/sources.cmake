list(APPEND PHONEMENET_TEST_SOURCES
  unit/train/train_fixtures.cpp
  unit/train/test_trainer.cpp)
