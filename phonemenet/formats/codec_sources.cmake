# The codecs, relative to phonemenet/: each parses the bytes it is given (the files are read in
# core/bytes), and each has a libFuzzer target in tests/fuzz/, which compiles this same list again
# with sanitizers (include this file; prefix ${PROJECT_SOURCE_DIR}/phonemenet/).
#   arkit         the 52 blendshape names and the tools' orders
#   tensor_bytes  byte helpers of npy and safetensors
#   npy           NumPy .npy
#   safetensors   .safetensors
#   mesh_io       meshes (OpenMesh: obj ply off stl)
#   wav           WAV (libsndfile)
#   livelink      Live Link Face UDP packets
#   llf_csv       Live Link Face CSV
#   beat_json     BEAT JSON
#   textgrid      Praat TextGrid
#   glb           glTF 2.0 binary (.glb) reader: chunks, checked JSON and sizes (no LibTorch)
set(PHONEMENET_CODEC_SOURCES
    formats/arkit.cpp formats/tensor_bytes.cpp formats/npy.cpp formats/safetensors.cpp formats/mesh_io.cpp
    formats/wav.cpp formats/livelink.cpp formats/llf_csv.cpp formats/beat_json.cpp formats/textgrid.cpp
    formats/glb.cpp)
