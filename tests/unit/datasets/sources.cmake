include(unit/datasets/sources_rig.cmake)
include(unit/datasets/sources_synthetic.cmake)
include(unit/datasets/sources_corpus.cmake)
