# formats-binary: NPY, safetensors, meshes (OpenMesh), WAV (libsndfile).
target_sources(phonemenet PRIVATE
  formats/tensor_bytes.cpp
  formats/npy.cpp
  formats/safetensors.cpp
  formats/mesh_io.cpp
  formats/wav.cpp
  formats/livelink.cpp)   # Live Link Face UDP packets
# formats-audio: speech input (any libsndfile container, mono, libsamplerate to 16 kHz, normalised).
target_sources(phonemenet PRIVATE formats/audio_input.cpp)
