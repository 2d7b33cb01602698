# phonemenet_add_fuzzer(fuzz_NAME file.cpp) lines, one per codec
phonemenet_add_fuzzer(fuzz_llf_csv fuzz_llf_csv.cpp)
phonemenet_add_fuzzer(fuzz_beat_json fuzz_beat_json.cpp)
phonemenet_add_fuzzer(fuzz_textgrid fuzz_textgrid.cpp)
phonemenet_add_fuzzer(fuzz_npy fuzz_npy.cpp)
phonemenet_add_fuzzer(fuzz_safetensors fuzz_safetensors.cpp)
phonemenet_add_fuzzer(fuzz_mesh fuzz_mesh.cpp)
phonemenet_add_fuzzer(fuzz_wav fuzz_wav.cpp)
