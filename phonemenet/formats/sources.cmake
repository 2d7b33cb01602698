target_sources(phonemenet PRIVATE
  formats/arkit.cpp)
# Per-workstream lists (explicit file names); absent until their files exist.
include(formats/sources_binary.cmake OPTIONAL)  # npy, safetensors, wav, mesh
include(formats/sources_text.cmake OPTIONAL)    # llf csv, beat json, textgrid
