# phonemenet_add_fuzzer(fuzz_NAME file.cpp) lines, one per codec
