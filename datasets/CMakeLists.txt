# Library `phonemenet_datasets`: rigs, corpus loaders, chunking, splits, cache, and
# the synthetic corpus generator. Depends on `phonemenet`, never the reverse.
include(sources.cmake)  # sets PHONEMENET_DATASETS_SOURCES (paths relative to this folder)
phonemenet_add_library(phonemenet_datasets datasets "${PHONEMENET_DATASETS_SOURCES}"
                       PUBLIC phonemenet PRIVATE OpenMeshCore Flite::Flite)
