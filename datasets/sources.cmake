set(PHONEMENET_DATASETS_SOURCES)
# Per-workstream lists; each appends to PHONEMENET_DATASETS_SOURCES (paths relative to datasets/).
include(sources_rig.cmake)        # BlendshapeRig, procedural rig, regions
include(synthetic/sources.cmake)  # synthetic corpus generator
include(sources_corpus.cmake)     # Sample, loaders, chunking, splits, cache
