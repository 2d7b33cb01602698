# formats-binary: NPY, safetensors, meshes (OpenMesh), WAV (libsndfile).
target_sources(phonemenet PRIVATE
  formats/tensor_io.cpp
  formats/mesh_io.cpp
  formats/wav.cpp)
