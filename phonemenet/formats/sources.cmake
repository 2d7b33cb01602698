target_sources(phonemenet PRIVATE
  formats/arkit.cpp)
include(formats/sources_binary.cmake)  # npy, safetensors, wav, mesh
include(formats/sources_text.cmake)    # llf csv, beat json, textgrid
