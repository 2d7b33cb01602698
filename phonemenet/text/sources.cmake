target_sources(phonemenet PRIVATE
  text/phones.cpp
  text/g2p.cpp
  text/speech.cpp)
