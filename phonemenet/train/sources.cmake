# train/ sources, relative to phonemenet/train/.
list(APPEND PHONEMENET_TRAIN_SOURCES checkpoint.cpp trainer.cpp)
