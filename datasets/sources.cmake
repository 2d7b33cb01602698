set(PHONEMENET_DATASETS_SOURCES)
# Per-workstream lists; each appends to PHONEMENET_DATASETS_SOURCES (paths relative to datasets/).
include(sources_rig.cmake OPTIONAL)        # BlendshapeRig, procedural rig, regions
include(synthetic/sources.cmake OPTIONAL)  # synthetic corpus generator
include(sources_corpus.cmake OPTIONAL)     # Sample, loaders, chunking, splits, cache
