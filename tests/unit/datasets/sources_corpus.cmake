list(APPEND PHONEMENET_TEST_SOURCES unit/datasets/test_corpus.cpp unit/datasets/test_corpus_repairs.cpp)
list(APPEND PHONEMENET_TEST_SOURCES unit/datasets/test_corpus_takes.cpp)
