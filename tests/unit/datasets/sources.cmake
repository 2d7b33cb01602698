include(unit/datasets/sources_rig.cmake OPTIONAL)
include(unit/datasets/sources_synthetic.cmake OPTIONAL)
include(unit/datasets/sources_corpus.cmake OPTIONAL)
