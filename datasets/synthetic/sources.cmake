# Synthetic COMOCAP-style corpus generator (owner: synth). Paths relative to datasets/.
list(APPEND PHONEMENET_DATASETS_SOURCES synthetic/articulation.cpp synthetic/corpus_writer.cpp)
