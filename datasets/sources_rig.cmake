list(APPEND PHONEMENET_DATASETS_SOURCES rig.cpp procedural_rig.cpp)
