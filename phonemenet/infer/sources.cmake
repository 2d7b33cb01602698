# infer/ sources, relative to phonemenet/train/.
list(APPEND PHONEMENET_TRAIN_SOURCES)
