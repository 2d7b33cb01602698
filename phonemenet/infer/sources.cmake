# infer/ sources, relative to phonemenet/train/.
#   synthesize  text -> deltas with a loaded run (G2P, K samples, long-text splitting)
list(APPEND PHONEMENET_TRAIN_SOURCES ../infer/synthesize.cpp)
