list(APPEND PHONEMENET_TEST_SOURCES
  unit/train/train_fixtures.cpp
  unit/train/test_trainer.cpp
  unit/train/test_trainer_select.cpp
  unit/train/test_stages.cpp
  unit/train/test_family.cpp
  unit/train/test_experiments.cpp
  unit/train/test_export.cpp
  unit/train/test_distributed.cpp
  unit/train/test_pretrain.cpp
  unit/train/test_view_security.cpp)
