# loaders: Sample, corpus loaders, chunking, splits, cache, torch::data integration.
list(APPEND PHONEMENET_DATASETS_SOURCES corpus.cpp cache.cpp torch_dataset.cpp)
