target_sources(phonemenet PRIVATE
  text/phones.cpp
  text/g2p.cpp
  text/speech.cpp
  text/align.cpp)  # forced alignment by DTW against flite speech
