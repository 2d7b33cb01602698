# infer/ sources, relative to phonemenet/train/.
#   synthesize  text -> deltas with a loaded run (G2P, K samples, long-text splitting)
#   stream      text -> paced ARKit frames (Live Link Face packets)
list(APPEND PHONEMENET_PIPELINE_SOURCES ../infer/synthesize.cpp ../infer/stream.cpp)
