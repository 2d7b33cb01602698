target_sources(phonemenet PRIVATE
  formats/arkit.cpp)
